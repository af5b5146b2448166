#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

// Dense kernels of the fast engine: y = act(x * W^T + b) [+ residual] over a tile of rows,
// with W packed once per precision. One binary carries a portable version, an AVX2+FMA one
// and an AVX-512 one (F, BW, VL, plus BF16 and VNNI for the reduced-precision weights); the
// best one the CPU supports is chosen at run time (like faiss's per-ISA hamming kernels).
namespace featurebooster::fast {

enum class Isa { kGeneric, kAvx2, kAvx512 };
enum class Precision { kFloat32, kBFloat16, kInt8 };

// The best ISA of this CPU, or the one forced by FEATUREBOOSTER_ISA=generic|avx2|avx512
// (lower only: asking for more than the CPU has throws featurebooster::Error).
Isa detect_isa();
bool isa_supported(Isa isa);
// avx512 reduced precision also needs AVX512-BF16 / AVX512-VNNI; AVX2 uses AVX-VNNI when
// present, else a slower exact emulation; generic is always exact scalar code.
bool precision_supported(Isa isa, Precision precision);
std::string isa_name(Isa isa);
std::string precision_name(Precision precision);

// A torch.nn.Linear (weight out x in, row-major; bias out) packed for one precision.
// Float32: W^T, out padded to a multiple of 16, zeros in the padding.
// BFloat16: pairs of consecutive inputs interleaved per output (the vdpbf16ps layout),
//   round-to-nearest-even from the float weights; in padded to even.
// Int8: symmetric per-output-channel scales (max |w| / 127), quads of consecutive inputs
//   interleaved per output (the vpdpbusd layout), in padded to a multiple of 4, plus the
//   column sums needed for unsigned activations; activations are quantised per row
//   (max |x| / 127, offset by 128) inside the kernel.
// Every precision stores its weights in panels of kPanel outputs: panel p (outputs 16p to
// 16p + 15) holds all of their inputs, one group (1 float, 2 bf16, 4 int8) after another, so a
// kernel walking the inputs for a column strip reads its weights as sequential streams (against
// one out_padded row per input: float32 boosts 3-6 % faster).
inline constexpr int kPanel = 16;

struct PackedLinear {
  int in = 0, out = 0;
  int in_padded = 0, out_padded = 0;
  Precision precision = Precision::kFloat32;
  std::vector<float> bias;               // out_padded, zeros in the padding
  std::vector<float> f32;                // kFloat32: panels of in x 16
  std::vector<std::uint16_t> bf16;       // kBFloat16: panels of (in_padded / 2) x 16 x 2
  std::vector<std::int8_t> i8;           // kInt8: panels of (in_padded / 4) x 16 x 4
  std::vector<float> scale;              // kInt8: out_padded, per output channel
  std::vector<std::int32_t> column_sum;  // kInt8: out_padded, sum over inputs of the int8 weights
};
PackedLinear pack_linear(const float* weight, const float* bias, int out, int in,
                         Precision precision);
// out = w with input k's weights multiplied by scale[k] (W diag(scale)), float32 only; out's
// buffers are reused. A product of x diag(scale) becomes one of x alone.
void scale_inputs(const PackedLinear& w, const float* scale, PackedLinear& out);

// What integers `count` floats hold, in one branch-free pass (no libm rounding calls): every
// value an integer in [0, 255] (bytes, as COLMAP's SIFT), or of magnitude <= 256 (so exact in
// bf16). Bytes are always exact in bf16.
struct IntegerKind {
  bool bytes = true;
  bool exact_in_bf16 = true;
};
IntegerKind integer_kind(const float* values, std::size_t count);

// Rows of bytes held as floats (every value an integer in [0, 255], as COLMAP's SIFT): weight
// (out x in) packed for linear_bytes() as int8 b - 128 in the int8 layout. Throws Error for a
// value that is not such an integer.
PackedLinear pack_bytes(const float* weight, int out, int in);
// Whether linear_bytes() runs: AVX-512 with VNNI.
bool bytes_supported(Isa isa);

enum class Activation { kNone, kReLU };

// y[r, 0..out) = act(sum_k x[r, k] * W[o, k] + b[o]) (+ residual[r, o] when residual is not
// null, added after the activation) for r < rows. Row strides are in floats; y may not alias
// x, it may alias residual. Any rows >= 0 (tails handled), any in/out.
void linear(Isa isa, const PackedLinear& w, const float* x, int rows, int x_stride, float* y,
            int y_stride, Activation activation, const float* residual = nullptr,
            int residual_stride = 0);

// y = x W^T exactly, for x (rows of bytes as floats, as pack_bytes() takes) and W from
// pack_bytes(): uint8 x int8 products (vpdpbusd) at four times the float32 rate, plus 128 times
// each row's sum; every value is exact below 2^24 (in <= 256). Throws Error unless
// bytes_supported(isa).
void linear_bytes(Isa isa, const PackedLinear& w, const float* x, int rows, int x_stride, float* y,
                  int y_stride);

// The AFT step of one tile straight from its query/key/value product, without storing the
// product: gates = sigmoid(query) (rows x d, contiguous) and the tile's running pool, per
// channel: the largest key so far, sum of e^(key - largest) and of e^(key - largest) * value.
// The pool must start at (-inf, 0, 0) for a tile; each call folds its rows in.
struct AftOutputs {
  float* gates = nullptr;
  float* largest = nullptr;
  float* sum = nullptr;
  float* acc = nullptr;
};

// Whether linear_aft() runs for this ISA and width: AVX-512, d a multiple of 32 (each 32-column
// strip of the product is then all queries, or the keys and values of 16 channels).
bool aft_fusable(Isa isa, int d);

// The output order linear_aft() expects of query/key/value weights (3d outputs, packed in this
// order): the d queries, then per group of 16 channels its 16 keys and its 16 values.
// aft_output_order(d)[i] is the original output (query o, key d + o, value 2d + o) at place i.
std::vector<int> aft_output_order(int d);

// x * W^T + b (no activation) for the reordered query/key/value weights `w`, written as `out`
// above. Throws featurebooster::Error when !aft_fusable(isa, d) or w is not 3d x d.
void linear_aft(Isa isa, const PackedLinear& w, const float* x, int rows, int x_stride, int d,
                const AftOutputs& out);

}  // namespace featurebooster::fast
