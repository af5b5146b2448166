#include "validation.hpp"

#include <featurebooster/core/recipes.hpp>
#include <featurebooster/eval/evaluation.hpp>

namespace fb = featurebooster;

namespace featurebooster::train {
namespace {

// The model's outputs (or, not boosted, the raw descriptors) of one view.
fb::RowMatrixXf outputs_of(fb::TorchBooster& model, const View& v, bool boosted) {
  torch::Tensor out = boosted ? model->forward(v.geometry, v.descriptors) : v.descriptors;
  out = out.to(torch::kCPU).contiguous();
  return Eigen::Map<const fb::RowMatrixXf>(out.data_ptr<float>(), out.size(0), out.size(1));
}

}  // namespace

// eval_hpatches's MMA@3 (hpatches_pair_accuracy()) of the model's outputs, over the pairs.
double validation_mma3(const std::vector<Pair>& pairs, fb::TorchBooster& model, bool boosted) {
  torch::NoGradGuard no_grad;
  const fb::ModelConfig& c = model->config();
  const bool binary =
      boosted ? c.binary : c.descriptor_input == fb::DescriptorInput::kBitsPlusMinusOne;
  const auto describe = [&](const View& v) {
    fb::MatchableDescriptors d;
    d.binary = binary;
    const fb::RowMatrixXf out = outputs_of(model, v, boosted);
    if (binary) {
      d.bits = fb::pack_signs(out);
    } else {
      d.floats = out;
    }
    return d;
  };
  double sum = 0.0;
  for (const Pair& p : pairs) {
    // A view without features (a blank image of a sequence) has no matches: accuracy 0, as
    // eval_hpatches counts it.
    if (p.first.keypoints.rows() == 0 || p.second.keypoints.rows() == 0) continue;
    sum += fb::hpatches_pair_accuracy(p.first.keypoints, describe(p.first), p.second.keypoints,
                                      describe(p.second), p.homography, {3.0})
               .accuracy[0];
  }
  return pairs.empty() ? 0.0 : sum / static_cast<double>(pairs.size());
}

// Matching accuracy of mutual nearest neighbours on real pairs (see labelled_accuracy()),
// averaged over the pairs.
fb::train::LabelledAccuracy real_validation(const std::vector<Pair>& pairs, fb::TorchBooster& model,
                                            bool boosted) {
  torch::NoGradGuard no_grad;
  const fb::ModelConfig& c = model->config();
  fb::train::LabelledAccuracy mean;
  for (const Pair& p : pairs) {
    const auto describe = [&](const View& v) { return outputs_of(model, v, boosted); };
    const bool binary =
        boosted ? c.binary : c.descriptor_input == fb::DescriptorInput::kBitsPlusMinusOne;
    const auto r = fb::train::labelled_accuracy(p, describe(p.first), describe(p.second), binary);
    mean.mma += r.mma;
    mean.correct_per_pair += r.correct_per_pair;
    mean.matches_per_pair += r.matches_per_pair;
  }
  if (!pairs.empty()) {
    const auto n = static_cast<double>(pairs.size());
    mean = {mean.mma / n, mean.correct_per_pair / n, mean.matches_per_pair / n};
  }
  return mean;
}

std::string summary(const fb::train::LabelledAccuracy& a) {
  return "MMA@3 " + std::to_string(a.mma) + ", correct " + std::to_string(a.correct_per_pair) +
         " of " + std::to_string(a.matches_per_pair) + " matches per pair";
}

}  // namespace featurebooster::train
