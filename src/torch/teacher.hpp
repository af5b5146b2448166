#pragma once

#include <torch/torch.h>

#include "featurebooster/core/weights.hpp"
#include "torch_model.hpp"

namespace featurebooster {

// A trained model whose distances a student learns to reproduce (see distillation_kl()): every
// candidate ranked, not only the labelled ones. A float teacher of a binary student gives the
// expected Hamming distance of the student's bit count (expected_hamming()); otherwise the
// teacher's own distances, which must then be on the student's scale (both float or both with
// the same bit count). Throws featurebooster::Error for a teacher of other inputs.
class DistillationTeacher {
 public:
  DistillationTeacher(const LoadedModel& teacher, const ModelConfig& student);
  // Constants (no gradient): keypoints of the first image by those of the second.
  torch::Tensor distances(const torch::Tensor& geometry1, const torch::Tensor& descriptors1,
                          const torch::Tensor& geometry2, const torch::Tensor& descriptors2);
  // Computes on `device` (its inputs must be there).
  void to(const torch::Device& device) { model_->to(device); }

 private:
  TorchBooster model_;
  bool binary_;
  int64_t student_bits_;  // 0: a float student
};

}  // namespace featurebooster
