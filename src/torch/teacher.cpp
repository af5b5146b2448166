#include "teacher.hpp"

#include "fastap.hpp"
#include "featurebooster/core/error.hpp"

namespace featurebooster {

DistillationTeacher::DistillationTeacher(const LoadedModel& teacher, const ModelConfig& student)
    : model_(teacher.config),
      binary_(teacher.config.binary),
      student_bits_(student.binary ? student.output_dim : 0) {
  const ModelConfig& t = teacher.config;
  const std::string what = "the teacher '" + t.name + "' of '" + student.name + "'";
  if (t.feature != student.feature || t.descriptor_input != student.descriptor_input ||
      t.descriptor_dim != student.descriptor_dim || t.keypoint_dim != student.keypoint_dim) {
    throw Error(what + " reads other features");
  }
  if (binary_ && (!student.binary || t.output_dim != student.output_dim)) {
    throw Error(what + ": a binary teacher needs a binary student of as many bits");
  }
  model_->import_tensors(teacher.tensors);
  model_->eval();
}

torch::Tensor DistillationTeacher::distances(const torch::Tensor& geometry1,
                                             const torch::Tensor& descriptors1,
                                             const torch::Tensor& geometry2,
                                             const torch::Tensor& descriptors2) {
  const torch::NoGradGuard no_grad;
  const torch::Tensor a = model_->forward(geometry1, descriptors1);
  const torch::Tensor b = model_->forward(geometry2, descriptors2);
  if (binary_) return binary_distances(a, b);
  return student_bits_ > 0 ? expected_hamming(a, b, student_bits_) : float_distances(a, b);
}

}  // namespace featurebooster
