#pragma once

// The constants of exp_in_place(), shared by its scalar and SIMD versions so that every ISA
// computes the same function: x = n ln2 + r with |r| <= ln2 / 2, e^r by its Taylor polynomial.
namespace featurebooster::fast::exp_constants {

constexpr float kMin = -87.0F;  // e^-87 is still a normal float
constexpr float kMax = 88.0F;   // 2^127 * e^r stays below FLT_MAX
constexpr float kLog2e = 1.44269504088896341F;
constexpr float kLn2High = 0.693145751953125F;  // ln 2 split so n * kLn2High is exact
constexpr float kLn2Low = 1.428606765330187045e-06F;
constexpr float kC2 = 1.0F / 2, kC3 = 1.0F / 6, kC4 = 1.0F / 24, kC5 = 1.0F / 120, kC6 = 1.0F / 720;

}  // namespace featurebooster::fast::exp_constants
