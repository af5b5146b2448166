// Run-time choice of the kernel ISA: CPU feature checks, the FEATUREBOOSTER_ISA override and
// the argument checks shared by every ISA.
#include <cpuid.h>

#include <cstdlib>
#include <string>

#include "fast/kernels.hpp"
#include "fast/kernels_internal.hpp"
#include "featurebooster/core/error.hpp"

namespace featurebooster::fast {
namespace {

struct CpuFeatures {
  bool avx2 = false;
  bool avx512 = false;  // F, BW, VL and DQ (the OS saves the state: libgcc checks XCR0)
  bool avx512_bf16 = false;
  bool avx512_vnni = false;
  bool avx_vnni = false;
};

// CPUID.(EAX=7, ECX=1):EAX bit 4, read directly: clang's __builtin_cpu_supports lacks
// "avxvnni". The OS saving the ymm state is checked with avx2.
bool cpu_has_avx_vnni() {
  unsigned eax = 0;
  unsigned ebx = 0;
  unsigned ecx = 0;
  unsigned edx = 0;
  return __get_cpuid_count(7, 1, &eax, &ebx, &ecx, &edx) != 0 && (eax & (1U << 4)) != 0;
}

const CpuFeatures& cpu() {
  static const CpuFeatures features = [] {
    __builtin_cpu_init();
    CpuFeatures f;
    f.avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    f.avx512 = f.avx2 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
               __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq");
    f.avx512_bf16 = f.avx512 && __builtin_cpu_supports("avx512bf16");
    f.avx512_vnni = f.avx512 && __builtin_cpu_supports("avx512vnni");
    f.avx_vnni = f.avx2 && cpu_has_avx_vnni();
    return f;
  }();
  return features;
}

}  // namespace

bool isa_supported(Isa isa) {
  switch (isa) {
    case Isa::kGeneric:
      return true;
    case Isa::kAvx2:
      return cpu().avx2;
    case Isa::kAvx512:
      return cpu().avx512;
  }
  return false;
}

bool precision_supported(Isa isa, Precision precision) {
  if (!isa_supported(isa)) return false;
  if (isa != Isa::kAvx512 || precision == Precision::kFloat32) return true;
  return precision == Precision::kBFloat16 ? cpu().avx512_bf16 : cpu().avx512_vnni;
}

Isa detect_isa() {
  const char* forced = std::getenv("FEATUREBOOSTER_ISA");
  if (forced == nullptr || *forced == '\0') {
    return isa_supported(Isa::kAvx512) ? Isa::kAvx512
           : isa_supported(Isa::kAvx2) ? Isa::kAvx2
                                       : Isa::kGeneric;
  }
  const std::string name = forced;
  for (const Isa isa : {Isa::kGeneric, Isa::kAvx2, Isa::kAvx512}) {
    if (name != isa_name(isa)) continue;
    if (!isa_supported(isa)) throw Error("FEATUREBOOSTER_ISA=" + name + ": this CPU lacks it");
    return isa;
  }
  throw Error("FEATUREBOOSTER_ISA=" + name + ": unknown, expected generic, avx2 or avx512");
}

namespace {

detail::LinearArgs rows_args(const float* x, int rows, int x_stride, float* y, int y_stride) {
  detail::LinearArgs args;
  args.x = x;
  args.rows = rows;
  args.x_stride = x_stride;
  args.y = y;
  args.y_stride = y_stride;
  return args;
}

}  // namespace

void linear(Isa isa, const PackedLinear& w, const float* x, int rows, int x_stride, float* y,
            int y_stride, Activation activation, const float* residual, int residual_stride) {
  if (rows < 0) throw Error("linear: negative row count");
  if (!precision_supported(isa, w.precision)) {
    throw Error("linear: " + precision_name(w.precision) + " is not supported with " +
                isa_name(isa) + " on this CPU");
  }
  if (rows == 0) return;
  if (x == nullptr || y == nullptr || x_stride < w.in || y_stride < w.out ||
      (residual != nullptr && residual_stride < w.out)) {
    throw Error("linear: null pointer or row stride below the width");
  }
  detail::LinearArgs args = rows_args(x, rows, x_stride, y, y_stride);
  args.relu = activation == Activation::kReLU;
  args.residual = residual;
  args.residual_stride = residual_stride;
  switch (isa) {
    case Isa::kGeneric:
      detail::linear_generic(w, args);
      break;
    case Isa::kAvx2:
      detail::linear_avx2(w, args, cpu().avx_vnni);
      break;
    case Isa::kAvx512:
      detail::linear_avx512(w, args);
      break;
  }
}

bool bytes_supported(Isa isa) {
  return isa == Isa::kAvx512 && isa_supported(isa) && cpu().avx512_vnni;
}

void linear_bytes(Isa isa, const PackedLinear& w, const float* x, int rows, int x_stride, float* y,
                  int y_stride) {
  if (!bytes_supported(isa)) {
    throw Error("linear_bytes: needs AVX-512 VNNI, not " + isa_name(isa) + " on this CPU");
  }
  if (w.precision != Precision::kInt8 || w.in > 256) {
    throw Error("linear_bytes: weights not packed by pack_bytes()");
  }
  if (rows < 0) throw Error("linear_bytes: negative row count");
  if (rows == 0) return;
  if (x == nullptr || y == nullptr || x_stride < w.in || y_stride < w.out) {
    throw Error("linear_bytes: null pointer or row stride below the width");
  }
  detail::LinearArgs args = rows_args(x, rows, x_stride, y, y_stride);
  args.bytes = true;
  detail::linear_avx512(w, args);
}

bool aft_fusable(Isa isa, int d) { return isa == Isa::kAvx512 && d > 0 && d % 32 == 0; }

std::vector<int> aft_output_order(int d) {
  std::vector<int> order;
  order.reserve(3 * static_cast<std::size_t>(d));
  for (int o = 0; o < d; ++o) order.push_back(o);
  for (int group = 0; group < d; group += 16) {
    for (int o = group; o < group + 16; ++o) order.push_back(d + o);
    for (int o = group; o < group + 16; ++o) order.push_back(2 * d + o);
  }
  return order;
}

void linear_aft(Isa isa, const PackedLinear& w, const float* x, int rows, int x_stride, int d,
                const AftOutputs& out) {
  if (!aft_fusable(isa, d)) {
    throw Error("linear_aft: needs AVX-512 and a width that is a multiple of 32, not " +
                isa_name(isa) + " and " + std::to_string(d));
  }
  if (w.in != d || w.out != 3 * d) throw Error("linear_aft: weights are not 3d x d");
  if (!precision_supported(isa, w.precision)) {
    throw Error("linear_aft: " + precision_name(w.precision) + " is not supported on this CPU");
  }
  if (rows < 0) throw Error("linear_aft: negative row count");
  if (rows == 0) return;
  if (x == nullptr || x_stride < d || out.gates == nullptr || out.largest == nullptr ||
      out.sum == nullptr || out.acc == nullptr) {
    throw Error("linear_aft: null pointer or row stride below the width");
  }
  detail::LinearArgs args;
  args.x = x;
  args.rows = rows;
  args.x_stride = x_stride;
  args.aft = &out;
  args.aft_d = d;
  detail::linear_avx512(w, args);
}

}  // namespace featurebooster::fast
