#pragma once

#include <cstddef>

#include "fast/kernels.hpp"

namespace featurebooster::fast {

// e^x for n floats in place, by the same range reduction and degree-6 polynomial on every ISA
// (relative error below 3e-7; inputs clamped to [-87, 88] so results stay finite and normal).
// std::exp costs ~20x more and the engine evaluates ~N x D of them per attention layer.
void exp_in_place(Isa isa, float* x, std::size_t n);

namespace detail {
void exp_in_place_avx2(float* x, std::size_t n);
void exp_in_place_avx512(float* x, std::size_t n);
}  // namespace detail

}  // namespace featurebooster::fast
