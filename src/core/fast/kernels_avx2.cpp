// AVX2 + FMA kernels (compiled with -mavx2 -mfma -mavxvnni, called only after a CPU check). A
// microkernel holds kRows x 16 outputs in 12 ymm accumulators; out_padded is a multiple of 16,
// so only the stores need masks. The int8 path uses AVX-VNNI only when the caller says the CPU
// has it; the emulation uses plain AVX2 (no vpdp* instructions).
#include <immintrin.h>

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "fast/kernels_internal.hpp"

namespace featurebooster::fast::detail {
namespace {

constexpr int kRows = 6;  // rows per microkernel
constexpr int kVecs = 2;  // 8-float vectors per microkernel row (16 columns)
constexpr int kLanes = 8;
constexpr std::ptrdiff_t kVecBf16 = std::ptrdiff_t{kLanes} * 2;  // bf16 weights per vector
constexpr std::ptrdiff_t kVecInt8 = std::ptrdiff_t{kLanes} * 4;  // int8 weights per vector

// One row block: the rows' x (and for bf16 / int8 their converted copy) and where y goes.
struct Block {
  const PackedLinear* w = nullptr;
  const LinearArgs* a = nullptr;
  int row = 0;                     // first row of the block
  std::int32_t* packed = nullptr;  // bf16-rounded floats / uint8 quads, one row per packed_stride
  int packed_stride = 0;
  std::array<float, kRows> scale{};  // int8: per-row activation scales
};

// Lanes [0, n) on, for maskload / maskstore.
__m256i lane_mask(int n) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(n), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

const float* x_row(const Block& b, int r) {
  return b.a->x + static_cast<std::ptrdiff_t>(b.row + r) * b.a->x_stride;
}

// act(acc) (+ residual) into rows [row, row + M), columns [col, col + 16) cut at out. The
// residual is read before y is written, so it may alias y.
template <int M>
void store(const Block& b, int col, __m256 (&acc)[M][kVecs]) {
  const LinearArgs& a = *b.a;
  for (int j = 0; j < kVecs; ++j) {
    const int c = col + kLanes * j;
    if (c >= b.w->out) break;
    const __m256i mask = lane_mask(b.w->out - c);
    for (int i = 0; i < M; ++i) {
      const std::ptrdiff_t row = b.row + i;
      __m256 v = acc[i][j];
      if (a.relu) v = _mm256_max_ps(_mm256_setzero_ps(), v);  // NaN propagates, as in generic
      if (a.residual) {
        v = _mm256_add_ps(v, _mm256_maskload_ps(a.residual + row * a.residual_stride + c, mask));
      }
      _mm256_maskstore_ps(a.y + row * a.y_stride + c, mask, v);
    }
  }
}

template <int M>
void init_bias(const PackedLinear& w, int col, __m256 (&acc)[M][kVecs]) {
  for (int j = 0; j < kVecs; ++j) {
    const __m256 bias = _mm256_loadu_ps(w.bias.data() + col + kLanes * std::ptrdiff_t{j});
    for (int i = 0; i < M; ++i) acc[i][j] = bias;
  }
}

struct F32 {
  static int packed_stride(const PackedLinear& /*w*/) { return 0; }
  static void prepare(Block& /*b*/, int /*m*/) {}

  template <int M>
  static void run(const Block& b, int col) {
    const PackedLinear& w = *b.w;
    __m256 acc[M][kVecs];
    init_bias<M>(w, col, acc);
    const float* x[M];
    for (int i = 0; i < M; ++i) x[i] = x_row(b, i);
    const int in = w.in;
    const float* wk = w.f32.data() + panel_index(in, col, 0, 1);  // the strip is one panel
    for (int k = 0; k < in; ++k, wk += kPanel) {
      const __m256 w0 = _mm256_loadu_ps(wk);
      const __m256 w1 = _mm256_loadu_ps(wk + kLanes);
      for (int i = 0; i < M; ++i) {
        const __m256 xv = _mm256_set1_ps(x[i][k]);  // a scalar load: no aliasing with acc
        acc[i][0] = _mm256_fmadd_ps(xv, w0, acc[i][0]);
        acc[i][1] = _mm256_fmadd_ps(xv, w1, acc[i][1]);
      }
    }
    store<M>(b, col, acc);
  }
};

// x rounded to bf16 (nearest even, kept as floats, zero padded); the weights are widened to
// floats, so each pair costs two FMAs.
struct Bf16 {
  static int packed_stride(const PackedLinear& w) { return round_up(w.in_padded, kLanes); }

  static void prepare(Block& b, int m) {
    const int in = b.w->in;
    const __m256i one = _mm256_set1_epi32(1);
    const __m256i half = _mm256_set1_epi32(0x7FFF);
    const __m256i high = _mm256_set1_epi32(static_cast<int>(0xFFFF0000U));
    const __m256i quiet = _mm256_set1_epi32(0x00400000);
    for (int r = 0; r < m; ++r) {
      const float* x = x_row(b, r);
      std::int32_t* dst = b.packed + static_cast<std::ptrdiff_t>(r) * b.packed_stride;
      for (int k = 0; k < b.packed_stride; k += kLanes) {
        const __m256 v = _mm256_maskload_ps(x + k, lane_mask(in - k));  // padding -> 0
        const __m256i bits = _mm256_castps_si256(v);
        const __m256i odd = _mm256_and_si256(_mm256_srli_epi32(bits, 16), one);
        __m256i rounded = _mm256_add_epi32(bits, _mm256_add_epi32(half, odd));
        const __m256 nan = _mm256_cmp_ps(v, v, _CMP_UNORD_Q);
        rounded = _mm256_castps_si256(_mm256_blendv_ps(
            _mm256_castsi256_ps(rounded), _mm256_castsi256_ps(_mm256_or_si256(bits, quiet)), nan));
        rounded = _mm256_and_si256(rounded, high);
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst + k), rounded);
      }
    }
  }

  template <int M>
  static void run(const Block& b, int col) {
    const PackedLinear& w = *b.w;
    __m256 acc[M][kVecs];
    init_bias<M>(w, col, acc);
    const __m256i high = _mm256_set1_epi32(static_cast<int>(0xFFFF0000U));
    const int in = w.in_padded;
    const std::uint16_t* wk = w.bf16.data() + panel_index(in / 2, col, 0, 2);
    for (int k = 0; k < in; k += 2, wk += std::ptrdiff_t{kPanel} * 2) {
      __m256 even[kVecs];
      __m256 odd[kVecs];
      for (int j = 0; j < kVecs; ++j) {
        const __m256i pairs =
            _mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk + kVecBf16 * j));
        even[j] = _mm256_castsi256_ps(_mm256_slli_epi32(pairs, 16));
        odd[j] = _mm256_castsi256_ps(_mm256_and_si256(pairs, high));
      }
      for (int i = 0; i < M; ++i) {
        const auto* x =
            reinterpret_cast<const float*>(b.packed + std::ptrdiff_t{i} * b.packed_stride + k);
        const __m256 x0 = _mm256_set1_ps(x[0]);
        const __m256 x1 = _mm256_set1_ps(x[1]);
        for (int j = 0; j < kVecs; ++j) {
          acc[i][j] = _mm256_fmadd_ps(x1, odd[j], _mm256_fmadd_ps(x0, even[j], acc[i][j]));
        }
      }
    }
    store<M>(b, col, acc);
  }
};

// x quantised per row to uint8 (q = round(x / scale) + 128), as one int32 per quad.
template <bool kVnni>
struct Int8 {
  static int packed_stride(const PackedLinear& w) { return round_up(w.in, kLanes) / 4; }

  static float row_scale(const float* x, int in) {
    const __m256 abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7FFFFFFF));
    __m256 max_abs = _mm256_setzero_ps();
    for (int k = 0; k < in; k += kLanes) {
      const __m256 v = _mm256_maskload_ps(x + k, lane_mask(in - k));
      max_abs = _mm256_max_ps(max_abs, _mm256_and_ps(v, abs_mask));
    }
    alignas(32) float lanes[kLanes];
    _mm256_store_ps(lanes, max_abs);
    const float top = *std::max_element(lanes, lanes + kLanes);
    return top > 0.0F ? top / 127.0F : 1.0F;  // as int8_row_scale()
  }

  static void prepare(Block& b, int m) {
    const int in = b.w->in;
    // Byte 0 of each int32, per 128-bit lane, gathered into the lane's low 4 bytes.
    const __m256i low_bytes =
        _mm256_setr_epi8(0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, 0, 4, 8, 12,
                         -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1);
    for (int r = 0; r < m; ++r) {
      const float* x = x_row(b, r);
      const float scale = row_scale(x, in);
      b.scale[r] = scale;
      const __m256 inverse = _mm256_set1_ps(1.0F / scale);  // as int8_quantise()
      auto* dst = reinterpret_cast<std::uint8_t*>(b.packed +
                                                  static_cast<std::ptrdiff_t>(r) * b.packed_stride);
      for (int k = 0; k < in; k += kLanes) {
        const __m256 v = _mm256_maskload_ps(x + k, lane_mask(in - k));  // padding -> 128
        __m256i q = _mm256_cvtps_epi32(_mm256_mul_ps(v, inverse));
        q = _mm256_min_epi32(_mm256_max_epi32(q, _mm256_set1_epi32(-127)), _mm256_set1_epi32(127));
        q = _mm256_shuffle_epi8(_mm256_add_epi32(q, _mm256_set1_epi32(128)), low_bytes);
        const __m128i bytes =
            _mm_unpacklo_epi32(_mm256_castsi256_si128(q), _mm256_extracti128_si256(q, 1));
        _mm_storel_epi64(reinterpret_cast<__m128i*>(dst + k), bytes);
      }
    }
  }

  // sum over the quad of u8 x * s8 w, added to acc per int32 lane.
  static __m256i dot(__m256i acc, __m256i x, __m256i w) {
    if constexpr (kVnni) {
      // In place through a tied operand: GCC 12 compiles _mm256_dpbusd_avx_epi32 in this loop
      // with a move per accumulator per step (see dpbusd() in kernels_avx512.cpp).
      asm("%{vex%} vpdpbusd %2, %1, %0" : "+x"(acc) : "x"(x), "x"(w));
      return acc;
    } else {
      // Exact: sign-extended 16-bit (w0, w2) and (w1, w3) against (q0, q2) and (q1, q3); each
      // pair sum fits in int32 (vpmaddubsw would saturate).
      const __m256i w_even = _mm256_srai_epi16(_mm256_slli_epi16(w, 8), 8);
      const __m256i w_odd = _mm256_srai_epi16(w, 8);
      const __m256i x_even = _mm256_and_si256(x, _mm256_set1_epi16(0xFF));
      const __m256i x_odd = _mm256_srli_epi16(x, 8);
      return _mm256_add_epi32(acc, _mm256_add_epi32(_mm256_madd_epi16(x_even, w_even),
                                                    _mm256_madd_epi16(x_odd, w_odd)));
    }
  }

  template <int M>
  static void run(const Block& b, int col) {
    const PackedLinear& w = *b.w;
    __m256i acc[M][kVecs];
    for (int i = 0; i < M; ++i) {
      for (int j = 0; j < kVecs; ++j) acc[i][j] = _mm256_setzero_si256();
    }
    const int quads = w.in_padded / 4;
    const std::int8_t* wk = w.i8.data() + panel_index(quads, col, 0, 4);
    for (int kq = 0; kq < quads; ++kq, wk += std::ptrdiff_t{kPanel} * 4) {
      __m256i wv[kVecs];
      for (int j = 0; j < kVecs; ++j) {
        wv[j] = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(wk + kVecInt8 * j));
      }
      for (int i = 0; i < M; ++i) {
        const __m256i xv = _mm256_set1_epi32(b.packed[i * b.packed_stride + kq]);
        for (int j = 0; j < kVecs; ++j) acc[i][j] = dot(acc[i][j], xv, wv[j]);
      }
    }
    // (acc - 128 * column_sum) * scale_row * scale_w + bias, as in the generic kernel.
    __m256 out[M][kVecs];
    for (int j = 0; j < kVecs; ++j) {
      const int c = col + kLanes * j;
      const __m256i offset = _mm256_slli_epi32(
          _mm256_loadu_si256(reinterpret_cast<const __m256i*>(w.column_sum.data() + c)), 7);
      const __m256 scale_w = _mm256_loadu_ps(w.scale.data() + c);
      const __m256 bias = _mm256_loadu_ps(w.bias.data() + c);
      for (int i = 0; i < M; ++i) {
        const __m256 centred = _mm256_cvtepi32_ps(_mm256_sub_epi32(acc[i][j], offset));
        const __m256 scale = _mm256_mul_ps(_mm256_set1_ps(b.scale[i]), scale_w);
        out[i][j] = _mm256_fmadd_ps(centred, scale, bias);
      }
    }
    store<M>(b, col, out);
  }
};

using BlockFn = void (*)(const Block&, int);

// The microkernel for every row count of a block: entry m - 1.
template <class K, std::size_t... I>
constexpr std::array<BlockFn, sizeof...(I)> make_table(std::index_sequence<I...> /*unused*/) {
  return {{&K::template run<static_cast<int>(I) + 1>...}};
}

template <class K>
void run(const PackedLinear& w, const LinearArgs& a) {
  static constexpr auto kTable = make_table<K>(std::make_index_sequence<kRows>{});
  // Per-thread scratch for the converted row block: grows once, no allocation per call.
  thread_local std::vector<std::int32_t> scratch;
  Block b;
  b.w = &w;
  b.a = &a;
  b.packed_stride = K::packed_stride(w);
  scratch.resize(std::max<std::size_t>(scratch.size(), std::size_t{kRows} * b.packed_stride));
  b.packed = scratch.data();
  for (int row = 0; row < a.rows; row += kRows) {
    const int m = std::min(kRows, a.rows - row);
    b.row = row;
    K::prepare(b, m);
    for (int col = 0; col < w.out; col += kVecs * kLanes) kTable[m - 1](b, col);
  }
}

}  // namespace

void linear_avx2(const PackedLinear& w, const LinearArgs& args, bool vnni) {
  switch (w.precision) {
    case Precision::kFloat32:
      run<F32>(w, args);
      break;
    case Precision::kBFloat16:
      run<Bf16>(w, args);
      break;
    case Precision::kInt8:
      if (vnni) {
        run<Int8<true>>(w, args);
      } else {
        run<Int8<false>>(w, args);
      }
      break;
  }
}

}  // namespace featurebooster::fast::detail
