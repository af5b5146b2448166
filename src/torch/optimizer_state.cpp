#include "optimizer_state.hpp"

#include "featurebooster/core/error.hpp"
#include "featurebooster/core/weights.hpp"

namespace featurebooster {
namespace {

std::string state_key(const torch::Tensor& parameter) {
  return c10::guts::to_string(parameter.unsafeGetTensorImpl());
}

Tensor to_tensor(const torch::Tensor& t) {
  const torch::Tensor c = t.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  Tensor out;
  out.shape.assign(c.sizes().begin(), c.sizes().end());
  out.data.assign(c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
  return out;
}

torch::Tensor from_tensor(const Tensor& t) {
  return torch::from_blob(const_cast<float*>(t.data.data()), t.shape, torch::kFloat32).clone();
}

}  // namespace

void save_optimizer_state(const std::string& path, torch::optim::AdamW& optimiser,
                          TorchBooster& model) {
  TensorMap tensors;
  std::map<std::string, std::string> steps;
  for (const auto& p : model->named_parameters()) {
    const auto it = optimiser.state().find(state_key(p.value()));
    if (it == optimiser.state().end()) continue;
    const auto& s = static_cast<const torch::optim::AdamWParamState&>(*it->second);
    tensors[p.key() + ".exp_avg"] = to_tensor(s.exp_avg());
    tensors[p.key() + ".exp_avg_sq"] = to_tensor(s.exp_avg_sq());
    steps[p.key() + ".step"] = std::to_string(s.step());
  }
  write_safetensors(path, tensors, steps);
}

void load_optimizer_state(const std::string& path, torch::optim::AdamW& optimiser,
                          TorchBooster& model) {
  const SafetensorsFile file = read_safetensors(path);
  for (const auto& p : model->named_parameters()) {
    const auto step = file.metadata.find(p.key() + ".step");
    if (step == file.metadata.end()) continue;
    auto s = std::make_unique<torch::optim::AdamWParamState>();
    s->step(std::stoll(step->second));
    for (const char* part : {".exp_avg", ".exp_avg_sq"}) {
      const auto t = file.tensors.find(p.key() + part);
      if (t == file.tensors.end()) throw Error(path + ": no '" + p.key() + part + "'");
      const torch::Tensor value = from_tensor(t->second).to(p.value().device());
      if (value.sizes() != p.value().sizes())
        throw Error(path + ": '" + p.key() + part + "' has the wrong shape");
      if (std::string(part) == ".exp_avg") {
        s->exp_avg(value);
      } else {
        s->exp_avg_sq(value);
      }
    }
    optimiser.state()[state_key(p.value())] = std::move(s);
  }
}

}  // namespace featurebooster
