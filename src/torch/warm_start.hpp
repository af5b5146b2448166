#pragma once

#include "featurebooster/config.hpp"
#include "featurebooster/weights.hpp"

namespace featurebooster {

// Initial weights that make the network start as (almost) the raw descriptor: the residual
// branches (geometry encoder, descriptor encoder, attention and feed-forward outputs) start at
// zero and the layer norms as plain standardisation, so the network computes
// final_proj(standardise(descriptor)). final_proj is the identity when the output keeps the
// descriptor's width (float SIFT: the centred SIFT; ORB: its own bits after tanh), otherwise
// random unit-length rows (SIFT to 256 bits: sign random projections, an LSH of the cosine).
// Training then starts where the boost term is already satisfied instead of far below it,
// which is what makes CPU-sized runs useful. Earlier layers keep random_weights(seed).
TensorMap raw_descriptor_start(const ModelConfig& config, unsigned seed);

}  // namespace featurebooster
