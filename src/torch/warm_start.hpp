#pragma once

#include "featurebooster/core/config.hpp"
#include "featurebooster/core/types.hpp"
#include "featurebooster/core/weights.hpp"

namespace featurebooster {

// Initial weights that make the network start as (almost) the raw descriptor, so that training
// starts where the boost term is already satisfied instead of far below it, which is what makes
// CPU-sized runs useful. The residual branches (geometry encoder, attention and feed-forward
// outputs) start at zero and the layer norms as plain standardisation.
//
// Standardisation removes each descriptor's mean, and with it the one number that separates the
// raw cosine from the centred one (Pearson's r, 2.6 MMA@3 points worse for SIFT). For float
// inputs the descriptor encoder therefore moves the mean onto a carrier direction w (unit,
// orthogonal to the all-ones vector): x = d - mean(d) 1 + (sum(d) / sqrt(D)) w, which keeps
// |x| = |d| and survives the layer norms; final_proj moves it back to the all-ones direction.
// The output is d minus its centred component along w, so w is the direction in which the
// centred `sample` descriptors vary least (an alternating-sign vector when no sample is given).
// Bit inputs (ORB, entries +-1) keep their signs through centring, so they skip the carrier.
//
// final_proj is that identity-like map when the output keeps the descriptor's width (float
// SIFT: the raw SIFT; ORB: its own bits after tanh), otherwise random unit rows, in blocks of
// orthonormal ones, applied after it (SIFT to 256 bits: sign random projections, an LSH of the
// cosine). Earlier layers
// keep random_weights(seed).
//
// RawMapping::kSquareRoot starts instead from the descriptor's elementwise square root (for SIFT,
// RootSIFT up to scale: the Hellinger kernel, which matches better than the raw cosine). Two ReLU
// units per channel give a + b relu(d - knot) fitted to sqrt on the sample's entries, scaled to
// dwarf the residual d; needs non-negative inputs and a descriptor encoder of 2 D, D, ... units.
enum class RawMapping { kIdentity, kSquareRoot };
TensorMap raw_descriptor_start(const ModelConfig& config, unsigned seed,
                               const RowMatrixXf& sample = RowMatrixXf(),
                               RawMapping mapping = RawMapping::kIdentity);

// A binary configuration's start from a trained float model of the same trunk (the same
// encoders and layers; float output, no last activation): every tensor is kept and the final
// projection is followed by the sign random projections of raw_descriptor_start(), so the start's
// bits are a locality-sensitive hash of the float model's descriptors and its Hamming distances
// estimate their angles. Throws featurebooster::Error when the trunks differ.
TensorMap binary_start_from_float(const ModelConfig& binary, const ModelConfig& float_config,
                                  const TensorMap& float_tensors, unsigned seed);

// The unit direction, orthogonal to the all-ones vector, in which the centred rows of `sample`
// vary least; an alternating +-1/sqrt(dim) vector for an empty sample.
Eigen::VectorXf least_varying_direction(const RowMatrixXf& sample, int dim);

}  // namespace featurebooster
