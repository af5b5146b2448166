#pragma once
// How the trainer scores a model: eval_hpatches's MMA@3 on homography pairs, and matching
// accuracy on real pairs; the best checkpoint is chosen by these.
#include <string>
#include <vector>

#include "multiview_pairs.hpp"
#include "torch_model.hpp"
#include "views.hpp"

namespace featurebooster::train {

// Mean MMA@3 of mutual nearest neighbours of the model's outputs (or, not boosted, of the raw
// descriptors), exactly as eval_hpatches measures a pair.
double validation_mma3(const std::vector<Pair>& pairs, TorchBooster& model, bool boosted);
// Matching accuracy of mutual nearest neighbours on real pairs (see labelled_accuracy()),
// averaged over the pairs.
LabelledAccuracy real_validation(const std::vector<Pair>& pairs, TorchBooster& model, bool boosted);
// "MMA@3 x, correct y of z matches per pair".
std::string summary(const LabelledAccuracy& a);

}  // namespace featurebooster::train
