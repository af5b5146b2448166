// AVX-512 kernels (compiled with -mavx512*, called only after a CPU check). A microkernel
// holds kRows x 32 outputs in 16 zmm accumulators and walks the whole input: each step loads
// two vectors of packed W (streamed from L2) and broadcasts one x value (or bf16 pair, or
// uint8 quad) per row from the row block, which stays in L1.
#include <immintrin.h>

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "fast/exp_avx512.hpp"
#include "fast/kernels_internal.hpp"

namespace featurebooster::fast::detail {
namespace {

constexpr int kRows = 8;  // rows per microkernel
constexpr int kVecs = 2;  // 16-float vectors per microkernel row (32 columns)
constexpr int kLanes = 16;
constexpr std::ptrdiff_t kVecBf16 = std::ptrdiff_t{kLanes} * 2;  // bf16 weights per vector
constexpr std::ptrdiff_t kVecInt8 = std::ptrdiff_t{kLanes} * 4;  // int8 weights per vector

// GCC 12's unmasked forms of these start from _mm512_undefined_*(), which trips
// -Wmaybe-uninitialized (GCC PR 105593); the zero-masked forms with every lane on are the same
// instructions.
constexpr __mmask16 kAll = 0xFFFF;
__m512 max_ps(__m512 a, __m512 b) { return _mm512_maskz_max_ps(kAll, a, b); }
__m512 to_float(__m512i v) { return _mm512_maskz_cvtepi32_ps(kAll, v); }
__m512i to_int(__m512 v) { return _mm512_maskz_cvtps_epi32(kAll, v); }

// acc += u8 quads of x . s8 quads of w (dpbf16: bf16 pairs), in place. In the microkernel loop
// GCC 12 gave _mm512_dpbusd_epi32 two register moves per accumulator per step and a spill,
// which cost the int8 boost 15-20 %; the tied "+v" operand keeps each accumulator in its
// register. The bf16 product is written the same way (no measured change, no moves either).
__m512i dpbusd(__m512i acc, __m512i x, __m512i w) {
  asm("vpdpbusd %2, %1, %0" : "+v"(acc) : "v"(x), "v"(w));
  return acc;
}
__m512 dpbf16(__m512 acc, __m512i x, __m512i w) {
  asm("vdpbf16ps %2, %1, %0" : "+v"(acc) : "v"(x), "v"(w));
  return acc;
}

// int8_quantise() of 16 floats: round to nearest even, clamp to [-127, 127], + 128. The upper
// clamp is the saturating narrowing; adding 128 to a byte in [-127, 127] flips its top bit.
__m128i quantise(__m512 x, __m512 inverse) {
  const __m512i q =
      _mm512_maskz_max_epi32(kAll, to_int(_mm512_mul_ps(x, inverse)), _mm512_set1_epi32(-127));
  return _mm_xor_si128(_mm512_maskz_cvtsepi32_epi8(kAll, q), _mm_set1_epi8(-128));
}

// One row block: the rows' x (and for bf16 / int8 their converted copy) and where y goes.
struct Block {
  const PackedLinear* w = nullptr;
  const LinearArgs* a = nullptr;
  int row = 0;                     // first row of the block
  std::int32_t* packed = nullptr;  // bf16 pairs / uint8 quads, one row per packed_stride
  int packed_stride = 0;
  std::array<float, kRows> scale{};  // int8: per-row activation scales
};

__mmask16 lane_mask(int n) {
  if (n >= kLanes) return 0xFFFF;
  return n <= 0 ? 0 : static_cast<__mmask16>((1U << n) - 1U);
}

const float* x_row(const Block& b, int r) {
  return b.a->x + static_cast<std::ptrdiff_t>(b.row + r) * b.a->x_stride;
}

// linear_aft()'s epilogue for one 32-column strip (NV == 2; aft_fusable() leaves no other):
// queries become gates; keys (vector 0) and values (vector 1) of 16 channels fold into the
// tile's running pool, rescaled when a row block raises the largest key.
template <int M, int NV>
[[gnu::always_inline]] inline void store_aft(const Block& b, int col, __m512 (&acc)[M][NV]) {
  if constexpr (NV == 2) {
    const AftOutputs& o = *b.a->aft;
    const int d = b.a->aft_d;
    const __m512 one = _mm512_set1_ps(1.0F);
    if (col < d) {  // as sigmoid_avx512()
#pragma GCC unroll 16
      for (int i = 0; i < M; ++i) {
        float* gates = o.gates + static_cast<std::ptrdiff_t>(b.row + i) * d + col;
        for (int j = 0; j < NV; ++j) {
          const __m512 e = exp16(_mm512_sub_ps(_mm512_setzero_ps(), acc[i][j]));
          _mm512_storeu_ps(gates + std::ptrdiff_t{kLanes} * j,
                           _mm512_div_ps(one, _mm512_add_ps(one, e)));
        }
      }
      return;
    }
    const int c = (col - d) / 2;  // the strip's first channel
    const __m512 before = _mm512_loadu_ps(o.largest + c);
    __m512 top = before;
#pragma GCC unroll 16
    for (int i = 0; i < M; ++i) top = max_ps(top, acc[i][0]);
    const __m512 rescale = exp16(_mm512_sub_ps(before, top));  // 0 for a tile's first block
    __m512 sum = _mm512_mul_ps(_mm512_loadu_ps(o.sum + c), rescale);
    __m512 pooled = _mm512_mul_ps(_mm512_loadu_ps(o.acc + c), rescale);
#pragma GCC unroll 16
    for (int i = 0; i < M; ++i) {
      const __m512 e = exp16(_mm512_sub_ps(acc[i][0], top));
      sum = _mm512_add_ps(sum, e);
      pooled = _mm512_fmadd_ps(e, acc[i][1], pooled);
    }
    _mm512_storeu_ps(o.largest + c, top);
    _mm512_storeu_ps(o.sum + c, sum);
    _mm512_storeu_ps(o.acc + c, pooled);
  }
}

// act(acc) (+ residual) into rows [row, row + M), columns [col, col + 16 * NV) cut at out. The
// residual is read before y is written, so it may alias y. Whole vectors load and store
// unmasked: a masked store to memory costs several times a plain one (perf put the masked
// epilogue at a fifth of the int8 kernel's time). Inlined, so acc stays in registers.
template <int M, int NV>
[[gnu::always_inline]] inline void store(const Block& b, int col, __m512 (&acc)[M][NV]) {
  const LinearArgs& a = *b.a;
  if (a.aft != nullptr) {
    store_aft<M, NV>(b, col, acc);
    return;
  }
  // Unrolled, so that acc is read from its registers, not stored and reloaded.
#pragma GCC unroll 4
  for (int j = 0; j < NV; ++j) {
    const int c = col + kLanes * j;
    const bool whole = b.w->out - c >= kLanes;
    const __mmask16 mask = lane_mask(b.w->out - c);
#pragma GCC unroll 16
    for (int i = 0; i < M; ++i) {
      const std::ptrdiff_t row = b.row + i;
      __m512 v = acc[i][j];
      if (a.relu) v = max_ps(_mm512_setzero_ps(), v);  // NaN propagates, as in generic
      float* y = a.y + row * a.y_stride + c;
      if (a.residual) {
        const float* residual = a.residual + row * a.residual_stride + c;
        v = _mm512_add_ps(
            v, whole ? _mm512_loadu_ps(residual) : _mm512_maskz_loadu_ps(mask, residual));
      }
      if (whole) {
        _mm512_storeu_ps(y, v);
      } else {
        _mm512_mask_storeu_ps(y, mask, v);
      }
    }
  }
}

struct F32 {
  static int packed_stride(const PackedLinear& /*w*/) { return 0; }
  static void prepare(Block& /*b*/, int /*m*/) {}

  template <int M, int NV>
  static void run(const Block& b, int col) {
    const PackedLinear& w = *b.w;
    __m512 acc[M][NV];
    for (int j = 0; j < NV; ++j) {
      const __m512 bias = _mm512_loadu_ps(w.bias.data() + col + kLanes * std::ptrdiff_t{j});
      for (int i = 0; i < M; ++i) acc[i][j] = bias;
    }
    const float* x[M];
    for (int i = 0; i < M; ++i) x[i] = x_row(b, i);
    const int in = w.in;
    // Vector j's weights: the next panel, one sequential stream per vector.
    const auto panel = static_cast<std::ptrdiff_t>(in) * kPanel;
    const float* wk = w.f32.data() + panel_index(in, col, 0, 1);
    // pack_linear() refuses in < 1: without this GCC keeps the accumulators on the stack for an
    // empty loop, two extra stores and a load per accumulator and call.
    if (in < 1) __builtin_unreachable();
#pragma GCC unroll 4  // one pointer step per row for four inputs, not 8 adds per input
    for (int k = 0; k < in; ++k, wk += kPanel) {
      __m512 wv[NV];
      for (int j = 0; j < NV; ++j) wv[j] = _mm512_loadu_ps(wk + panel * j);
      for (int i = 0; i < M; ++i) {
        const __m512 xv = _mm512_set1_ps(x[i][k]);
        for (int j = 0; j < NV; ++j) acc[i][j] = _mm512_fmadd_ps(xv, wv[j], acc[i][j]);
      }
    }
    store<M, NV>(b, col, acc);
  }
};

// x rounded to bf16 pairs (round to nearest even, zero padded), as one int32 per pair.
struct Bf16 {
  static int packed_stride(const PackedLinear& w) { return round_up(w.in, 2 * kLanes) / 2; }

  static void prepare(Block& b, int m) {
    const int in = b.w->in;
    for (int r = 0; r < m; ++r) {
      const float* x = x_row(b, r);
      std::int32_t* dst = b.packed + static_cast<std::ptrdiff_t>(r) * b.packed_stride;
      for (int k = 0; k < in; k += 2 * kLanes, dst += kLanes) {
        const __m512 lo = _mm512_maskz_loadu_ps(lane_mask(in - k), x + k);
        const __m512 hi = _mm512_maskz_loadu_ps(lane_mask(in - k - kLanes), x + k + kLanes);
        _mm512_storeu_si512(dst, reinterpret_cast<__m512i>(_mm512_cvtne2ps_pbh(hi, lo)));
      }
    }
  }

  template <int M, int NV>
  static void run(const Block& b, int col) {
    const PackedLinear& w = *b.w;
    __m512 acc[M][NV];
    for (int j = 0; j < NV; ++j) {
      const __m512 bias = _mm512_loadu_ps(w.bias.data() + col + kLanes * std::ptrdiff_t{j});
      for (int i = 0; i < M; ++i) acc[i][j] = bias;
    }
    const int pairs = w.in_padded / 2;
    const auto panel = static_cast<std::ptrdiff_t>(pairs) * kVecBf16;
    const std::uint16_t* wk = w.bf16.data() + panel_index(pairs, col, 0, 2);
    for (int kp = 0; kp < pairs; ++kp, wk += kVecBf16) {
      __m512i wv[NV];
      for (int j = 0; j < NV; ++j) wv[j] = _mm512_loadu_si512(wk + panel * j);
      for (int i = 0; i < M; ++i) {
        const __m512i xv = _mm512_set1_epi32(b.packed[i * b.packed_stride + kp]);
        for (int j = 0; j < NV; ++j) acc[i][j] = dpbf16(acc[i][j], xv, wv[j]);
      }
    }
    store<M, NV>(b, col, acc);
  }
};

// acc = the block's uint8 quads . w's int8 quads over all inputs, for the Int8 and Bytes kernels.
template <int M, int NV>
[[gnu::always_inline]] inline void accumulate_int8(const Block& b, int col, __m512i (&acc)[M][NV]) {
  const PackedLinear& w = *b.w;
  for (int i = 0; i < M; ++i) {
    for (int j = 0; j < NV; ++j) acc[i][j] = _mm512_setzero_si512();
  }
  const int quads = w.in_padded / 4;
  const auto panel = static_cast<std::ptrdiff_t>(quads) * kVecInt8;
  const std::int8_t* wk = w.i8.data() + panel_index(quads, col, 0, 4);
  if (quads < 1) __builtin_unreachable();  // as in F32: no accumulators on the stack
  for (int kq = 0; kq < quads; ++kq, wk += kVecInt8) {
    __m512i wv[NV];
    for (int j = 0; j < NV; ++j) wv[j] = _mm512_loadu_si512(wk + panel * j);
    for (int i = 0; i < M; ++i) {
      const __m512i xv = _mm512_set1_epi32(b.packed[i * b.packed_stride + kq]);
      for (int j = 0; j < NV; ++j) acc[i][j] = dpbusd(acc[i][j], xv, wv[j]);
    }
  }
}

// x quantised per row to uint8 (q = round(x / scale) + 128), as one int32 per quad.
struct Int8 {
  static int packed_stride(const PackedLinear& w) { return round_up(w.in, kLanes) / 4; }

  static void prepare(Block& b, int m) {
    const int in = b.w->in;
    const int whole = in / kLanes * kLanes;  // full vectors load unmasked
    for (int r = 0; r < m; ++r) {
      const float* x = x_row(b, r);
      __m512 max_abs = _mm512_setzero_ps();
      for (int k = 0; k < whole; k += kLanes) {
        max_abs = max_ps(max_abs, _mm512_abs_ps(_mm512_loadu_ps(x + k)));
      }
      if (whole < in) {
        max_abs =
            max_ps(max_abs, _mm512_abs_ps(_mm512_maskz_loadu_ps(lane_mask(in - whole), x + whole)));
      }
      alignas(64) float lanes[kLanes];
      _mm512_store_ps(lanes, max_abs);
      const float top = *std::max_element(lanes, lanes + kLanes);
      const float scale = top > 0.0F ? top / 127.0F : 1.0F;  // as int8_row_scale()
      b.scale[r] = scale;
      const __m512 inverse = _mm512_set1_ps(1.0F / scale);  // as int8_quantise()
      auto* dst = reinterpret_cast<std::uint8_t*>(b.packed +
                                                  static_cast<std::ptrdiff_t>(r) * b.packed_stride);
      for (int k = 0; k < whole; k += kLanes) {
        _mm_storeu_si128(reinterpret_cast<__m128i*>(dst + k),
                         quantise(_mm512_loadu_ps(x + k), inverse));
      }
      if (whole < in) {  // the padding quantises 0 -> 128
        _mm_storeu_si128(
            reinterpret_cast<__m128i*>(dst + whole),
            quantise(_mm512_maskz_loadu_ps(lane_mask(in - whole), x + whole), inverse));
      }
    }
  }

  template <int M, int NV>
  static void run(const Block& b, int col) {
    const PackedLinear& w = *b.w;
    __m512i acc[M][NV];
    accumulate_int8<M, NV>(b, col, acc);
    // (acc - 128 * column_sum) * scale_row * scale_w + bias, as in the generic kernel.
    __m512 out[M][NV];
    for (int j = 0; j < NV; ++j) {
      const int c = col + kLanes * j;
      const __m512i offset =
          _mm512_mullo_epi32(_mm512_loadu_si512(w.column_sum.data() + c), _mm512_set1_epi32(128));
      const __m512 scale_w = _mm512_loadu_ps(w.scale.data() + c);
      const __m512 bias = _mm512_loadu_ps(w.bias.data() + c);
      for (int i = 0; i < M; ++i) {
        const __m512 centred = to_float(_mm512_sub_epi32(acc[i][j], offset));
        const __m512 scale = _mm512_mul_ps(_mm512_set1_ps(b.scale[i]), scale_w);
        out[i][j] = _mm512_fmadd_ps(centred, scale, bias);
      }
    }
    store<M, NV>(b, col, out);
  }
};

// x of bytes held as floats, as uint8 quads (zero padded); w from pack_bytes() holds b - 128,
// so acc = sum x (b - 128) and the product is acc + 128 sum x (kept per row in Block::scale).
struct Bytes {
  static int packed_stride(const PackedLinear& w) { return round_up(w.in, kLanes) / 4; }

  static void prepare(Block& b, int m) {
    const int in = b.w->in;
    for (int r = 0; r < m; ++r) {
      const float* x = x_row(b, r);
      auto* dst = reinterpret_cast<std::uint8_t*>(b.packed +
                                                  static_cast<std::ptrdiff_t>(r) * b.packed_stride);
      __m512 sum = _mm512_setzero_ps();
      for (int k = 0; k < in; k += kLanes) {
        const __m512 v = _mm512_maskz_loadu_ps(lane_mask(in - k), x + k);
        sum = _mm512_add_ps(sum, v);
        _mm_storeu_si128(reinterpret_cast<__m128i*>(dst + k),
                         _mm512_maskz_cvtusepi32_epi8(kAll, to_int(v)));
      }
      alignas(64) float lanes[kLanes];
      _mm512_store_ps(lanes, sum);
      float total = 0.0F;  // integers below 2^16: exact in any order
      for (const float l : lanes) total += l;
      b.scale[r] = 128.0F * total;
    }
  }

  template <int M, int NV>
  static void run(const Block& b, int col) {
    __m512i acc[M][NV];
    accumulate_int8<M, NV>(b, col, acc);
    __m512 out[M][NV];
    for (int i = 0; i < M; ++i) {
      const __m512 offset = _mm512_set1_ps(b.scale[i]);
      for (int j = 0; j < NV; ++j) out[i][j] = _mm512_add_ps(to_float(acc[i][j]), offset);
    }
    store<M, NV>(b, col, out);
  }
};

using BlockFn = void (*)(const Block&, int);

// The microkernel for every (rows, vectors) tail shape: entry (m - 1) * kVecs + nv - 1.
template <class K, std::size_t... I>
constexpr std::array<BlockFn, sizeof...(I)> make_table(std::index_sequence<I...> /*unused*/) {
  return {{&K::template run<static_cast<int>(I) / kVecs + 1, static_cast<int>(I) % kVecs + 1>...}};
}

template <class K>
void run(const PackedLinear& w, const LinearArgs& a) {
  static constexpr auto kTable = make_table<K>(std::make_index_sequence<kRows * kVecs>{});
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
    for (int col = 0; col < w.out; col += kVecs * kLanes) {
      const int nv = std::min(kVecs, (w.out_padded - col) / kLanes);
      kTable[(m - 1) * kVecs + nv - 1](b, col);
    }
  }
}

}  // namespace

void linear_avx512(const PackedLinear& w, const LinearArgs& args) {
  switch (w.precision) {
    case Precision::kFloat32:
      run<F32>(w, args);
      break;
    case Precision::kBFloat16:
      run<Bf16>(w, args);
      break;
    case Precision::kInt8:
      if (args.bytes) {
        run<Bytes>(w, args);
      } else {
        run<Int8>(w, args);
      }
      break;
  }
}

}  // namespace featurebooster::fast::detail
