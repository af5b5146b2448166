#pragma once

#include <torch/torch.h>

namespace featurebooster {

// FastAP (Cakir et al., CVPR 2019): average precision approximated with a soft histogram of
// distances, differentiable in the distances.
// distances: Q x M in [0, max_distance]; labels: Q x M with 1 (positive), 0 (negative) and -1
// (ignored). Returns the AP of each query (Q) and a mask of the queries that have a positive.
struct FastApResult {
  torch::Tensor ap;
  torch::Tensor valid;
};
FastApResult fastap(const torch::Tensor& distances, const torch::Tensor& labels,
                    double max_distance, int64_t bins = 10);

// The FastAP of a pair's queries: those of the first image against the second and, with
// `both_ways`, then those of the second against the first (a mutual match needs both right).
FastApResult pair_fastap(const torch::Tensor& distances, const torch::Tensor& labels,
                         double max_distance, int64_t bins, bool both_ways);

// Keypoints without any correspondence (no positive in their row; with `both_ways` also the
// columns) make the false mutual matches, and FastAP never sees them: mean over them of
// max(0, margin - their nearest distance), 0 when there are none.
torch::Tensor unmatched_penalty(const torch::Tensor& distances, const torch::Tensor& labels,
                                double margin, bool both_ways);

// What mutual nearest-neighbour matching rewards, which FastAP over the labelled keypoints does
// not see: each keypoint's correspondences must be nearer than every other keypoint of the other
// image, those without a correspondence included. With logits -distance / (max_distance *
// temperature) and ignored entries (-1) left out, the mean over rows with a positive of
// -log(softmax mass on the positives), averaged with the same over the columns (the matching
// test of both images). 0 when no row or column has a positive.
torch::Tensor matching_nce(const torch::Tensor& distances, const torch::Tensor& labels,
                           double max_distance, double temperature);

// What MMA measures: the share of mutual nearest-neighbour matches that are correct, which the
// recall-minded terms above trade away for more matches. Softened by the dual softmax
// P = softmax over each row * softmax over each column of the matching term's logits (ignored
// entries left out), it is sum(P on positives) / sum(P); this is 1 minus that share.
torch::Tensor mutual_precision_loss(const torch::Tensor& distances, const torch::Tensor& labels,
                                    double max_distance, double temperature);

// The same soft mutual matches' mass on non-correspondences (label 0), per keypoint (the mean of
// the two images' counts): the false mutual matches alone, so that, unlike the share above,
// uncertain correct matches are not given up to raise it.
torch::Tensor mutual_false_matches(const torch::Tensor& distances, const torch::Tensor& labels,
                                   double max_distance, double temperature);

// Distillation from a teacher's distances (constants): each row's softmax over the other image's
// keypoints, logits -distance / (max_distance * temperature), should be the teacher's; the mean
// over rows of KL(teacher || student), averaged with the same over the columns. Unlike the
// labels, the teacher ranks every candidate, those without a correspondence included.
torch::Tensor distillation_kl(const torch::Tensor& distances, const torch::Tensor& teacher,
                              double max_distance, double temperature);

// The Hamming distance that `bits` sign random projections of unit rows a and b have in
// expectation: bits * angle(a, b) / pi. A float teacher's distances on a binary student's scale.
torch::Tensor expected_hamming(const torch::Tensor& a, const torch::Tensor& b, int64_t bits);

// Float descriptors (unit rows): 2 - 2 a.b, in [0, 4].
torch::Tensor float_distances(const torch::Tensor& a, const torch::Tensor& b);
// Binary descriptors from tanh outputs: signs in the forward pass, the tanh gradient in the
// backward pass (straight-through); (D - a.b) / 2, in [0, D].
torch::Tensor binary_distances(const torch::Tensor& a, const torch::Tensor& b);
// A binary model's distances relaxed by `sharpness` (continuation, as in HashNet): with
// t = tanh(sharpness * z / rms(z)) per row of the projections za, zb, D/4 * (2 - 2 cos(ta, tb)).
// Near 0 this is the float distance of z on the bits' scale; as it grows, t tends to sign(z)
// and the distance to the Hamming distance, without straight-through's blind gradient.
torch::Tensor annealed_binary_distances(const torch::Tensor& za, const torch::Tensor& zb,
                                        double sharpness);

// The paper's loss: mean (1 - AP(boosted)) + lambda * mean(max(0, AP(original) / AP(boosted) - 1))
// over the valid queries: boosting must not do worse than the original descriptor. kPair
// compares the pair's mean APs instead: on real pairs a query the original ranks well and the
// boosted one badly (AP 1e-3) gives a ratio of hundreds, one query then outweighs the pair.
enum class BoostTerm { kPerQuery, kPair };
torch::Tensor booster_loss(const FastApResult& boosted, const FastApResult& original,
                           double lambda = 10.0, BoostTerm term = BoostTerm::kPerQuery);

}  // namespace featurebooster
