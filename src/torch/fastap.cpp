#include "fastap.hpp"

namespace featurebooster {

FastApResult fastap(const torch::Tensor& distances, const torch::Tensor& labels,
                    double max_distance, int64_t bins) {
  const auto options = distances.options();
  const torch::Tensor positive = (labels == 1).to(options.dtype());
  const torch::Tensor negative = (labels == 0).to(options.dtype());
  // Triangular kernels centred on `bins` evenly spaced distances: Q x M x bins.
  const double delta = max_distance / static_cast<double>(bins - 1);
  const torch::Tensor centres = torch::linspace(0.0, max_distance, bins, options);
  const torch::Tensor pulse = torch::relu(1.0 - (distances.unsqueeze(-1) - centres).abs() / delta);
  const torch::Tensor h_pos = (pulse * positive.unsqueeze(-1)).sum(1);  // Q x bins
  const torch::Tensor h_all = h_pos + (pulse * negative.unsqueeze(-1)).sum(1);
  const torch::Tensor cum_pos = h_pos.cumsum(1);
  const torch::Tensor cum_all = h_all.cumsum(1);
  const torch::Tensor n_pos = positive.sum(1);
  // Empty leading bins have 0 / 0: they contribute nothing (h_pos is 0 there too).
  const torch::Tensor precision = cum_pos / cum_all.clamp_min(1e-8);
  FastApResult r;
  r.valid = n_pos > 0;
  r.ap = (h_pos * precision).sum(1) / n_pos.clamp_min(1.0);
  return r;
}

torch::Tensor float_distances(const torch::Tensor& a, const torch::Tensor& b) {
  return (2.0 - 2.0 * torch::matmul(a, b.t())).clamp_min(0.0);
}

torch::Tensor binary_distances(const torch::Tensor& a, const torch::Tensor& b) {
  const auto straight_through = [](const torch::Tensor& t) {
    return t + (torch::sign(t) - t).detach();
  };
  return (static_cast<double>(a.size(1)) -
          torch::matmul(straight_through(a), straight_through(b).t())) /
         2.0;
}

torch::Tensor booster_loss(const FastApResult& boosted, const FastApResult& original,
                           double lambda) {
  const torch::Tensor valid = boosted.valid & original.valid;
  const torch::Tensor count = valid.sum().clamp_min(1).to(boosted.ap.dtype());
  const torch::Tensor mask = valid.to(boosted.ap.dtype());
  const torch::Tensor ap = boosted.ap;
  const torch::Tensor ratio = original.ap.detach() / ap.clamp_min(1e-6);
  return ((1.0 - ap) * mask).sum() / count +
         lambda * (torch::relu(ratio - 1.0) * mask).sum() / count;
}

}  // namespace featurebooster
