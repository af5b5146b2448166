#include "fastap.hpp"

#include <algorithm>
#include <limits>

namespace featurebooster {

FastApResult fastap(const torch::Tensor& distances, const torch::Tensor& labels,
                    double max_distance, int64_t bins) {
  const auto options = distances.options();
  const torch::Tensor positive = (labels == 1).to(options.dtype());
  const torch::Tensor negative = (labels == 0).to(options.dtype());
  // Triangular kernels centred on `bins` evenly spaced distances: a distance adds to the two
  // bins around it, (1 - f) and f. Scattering those two weights gives the same histograms as
  // evaluating every kernel (Q x M x bins) in a tenth of the memory traffic.
  const double delta = max_distance / static_cast<double>(bins - 1);
  const torch::Tensor t = distances.clamp(0.0, max_distance) / delta;
  const torch::Tensor low =
      t.detach().floor().clamp(0, static_cast<double>(bins - 2)).to(torch::kLong);
  const torch::Tensor f = t - low.to(options.dtype());
  const auto histogram = [&](const torch::Tensor& mask) {
    const torch::Tensor h = torch::zeros({distances.size(0), bins}, options);
    return h.scatter_add(1, low, (1.0 - f) * mask).scatter_add(1, low + 1, f * mask);
  };
  const torch::Tensor h_pos = histogram(positive);  // Q x bins
  const torch::Tensor h_all = h_pos + histogram(negative);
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

FastApResult pair_fastap(const torch::Tensor& distances, const torch::Tensor& labels,
                         double max_distance, int64_t bins, bool both_ways) {
  FastApResult r = fastap(distances, labels, max_distance, bins);
  if (!both_ways) return r;
  const FastApResult back = fastap(distances.t(), labels.t(), max_distance, bins);
  return {torch::cat({r.ap, back.ap}), torch::cat({r.valid, back.valid})};
}

torch::Tensor unmatched_penalty(const torch::Tensor& distances, const torch::Tensor& labels,
                                double margin, bool both_ways) {
  const auto one_way = [margin](const torch::Tensor& d, const torch::Tensor& l) {
    const torch::Tensor alone = ((l == 1).sum(1) == 0).to(d.dtype());
    return std::make_pair((torch::relu(margin - std::get<0>(d.min(1))) * alone).sum(), alone.sum());
  };
  auto [sum, count] = one_way(distances, labels);
  if (both_ways) {
    const auto [back_sum, back_count] = one_way(distances.t(), labels.t());
    sum = sum + back_sum;
    count = count + back_count;
  }
  return sum / count.clamp_min(1.0);
}

namespace {

// The logits of the matching and distillation terms' softmaxes.
torch::Tensor softmax_logits(const torch::Tensor& distances, double max_distance,
                             double temperature) {
  return -distances / (max_distance * temperature);
}

}  // namespace

torch::Tensor matching_nce(const torch::Tensor& distances, const torch::Tensor& labels,
                           double max_distance, double temperature) {
  const double inf = std::numeric_limits<double>::infinity();
  const torch::Tensor logits =
      softmax_logits(distances, max_distance, temperature).masked_fill(labels == -1, -inf);
  const auto one_way = [inf](const torch::Tensor& z, const torch::Tensor& l) {
    const torch::Tensor positive = l == 1;
    const torch::Tensor has = positive.any(1);
    // Rows without a positive would give -inf - (-inf): keep them out before the log-sum-exp.
    const torch::Tensor kept = z.index({has});
    const torch::Tensor on_positives =
        torch::logsumexp(kept.masked_fill(~positive.index({has}), -inf), 1);
    return (torch::logsumexp(kept, 1) - on_positives).sum() / has.sum().clamp_min(1).to(z.dtype());
  };
  return 0.5 * (one_way(logits, labels) + one_way(logits.t(), labels.t()));
}

namespace {

// Soft mutual nearest neighbours: softmax over each row times softmax over each column of the
// matching term's logits, ignored entries left out (a large finite logit, not -inf, so that a
// row or column that is all ignored gives no NaN).
torch::Tensor dual_softmax(const torch::Tensor& distances, const torch::Tensor& labels,
                           double max_distance, double temperature) {
  const torch::Tensor logits =
      softmax_logits(distances, max_distance, temperature).masked_fill(labels == -1, -1e9);
  return torch::softmax(logits, 1) * torch::softmax(logits, 0) * (labels != -1).to(logits.dtype());
}

}  // namespace

torch::Tensor mutual_precision_loss(const torch::Tensor& distances, const torch::Tensor& labels,
                                    double max_distance, double temperature) {
  const torch::Tensor p = dual_softmax(distances, labels, max_distance, temperature);
  return 1.0 - (p * (labels == 1).to(p.dtype())).sum() / p.sum().clamp_min(1e-12);
}

torch::Tensor mutual_false_matches(const torch::Tensor& distances, const torch::Tensor& labels,
                                   double max_distance, double temperature) {
  const torch::Tensor p = dual_softmax(distances, labels, max_distance, temperature);
  const double keypoints = 0.5 * static_cast<double>(labels.size(0) + labels.size(1));
  return (p * (labels == 0).to(p.dtype())).sum() / std::max(keypoints, 1.0);
}

torch::Tensor distillation_kl(const torch::Tensor& distances, const torch::Tensor& teacher,
                              double max_distance, double temperature) {
  const torch::Tensor student_logits = softmax_logits(distances, max_distance, temperature);
  const torch::Tensor teacher_logits = softmax_logits(teacher.detach(), max_distance, temperature);
  const auto one_way = [](const torch::Tensor& s, const torch::Tensor& t) {
    const torch::Tensor log_t = torch::log_softmax(t, 1);
    return (log_t.exp() * (log_t - torch::log_softmax(s, 1))).sum(1).mean();
  };
  return 0.5 * (one_way(student_logits, teacher_logits) +
                one_way(student_logits.t(), teacher_logits.t()));
}

torch::Tensor expected_hamming(const torch::Tensor& a, const torch::Tensor& b, int64_t bits) {
  const double pi = 3.14159265358979323846;
  return torch::acos(torch::matmul(a, b.t()).clamp(-1.0, 1.0)) * (static_cast<double>(bits) / pi);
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

torch::Tensor annealed_binary_distances(const torch::Tensor& za, const torch::Tensor& zb,
                                        double sharpness) {
  namespace F = torch::nn::functional;
  const auto relaxed_signs = [sharpness](const torch::Tensor& z) {
    const torch::Tensor rms = z.square().mean(1, /*keepdim=*/true).sqrt().clamp_min(1e-12);
    return F::normalize(torch::tanh(z * (sharpness / rms)), F::NormalizeFuncOptions().dim(1));
  };
  return float_distances(relaxed_signs(za), relaxed_signs(zb)) *
         (static_cast<double>(za.size(1)) / 4.0);
}

torch::Tensor booster_loss(const FastApResult& boosted, const FastApResult& original, double lambda,
                           BoostTerm term) {
  const torch::Tensor valid = boosted.valid & original.valid;
  const torch::Tensor count = valid.sum().clamp_min(1).to(boosted.ap.dtype());
  const torch::Tensor mask = valid.to(boosted.ap.dtype());
  const torch::Tensor ap = boosted.ap;
  const torch::Tensor one_minus_ap = ((1.0 - ap) * mask).sum() / count;
  if (term == BoostTerm::kPair) {
    const torch::Tensor mean_ap = (ap * mask).sum() / count;
    const torch::Tensor ratio =
        (original.ap.detach() * mask).sum() / count / mean_ap.clamp_min(1e-6);
    return one_minus_ap + lambda * torch::relu(ratio - 1.0);
  }
  const torch::Tensor ratio = original.ap.detach() / ap.clamp_min(1e-6);
  return one_minus_ap + lambda * (torch::relu(ratio - 1.0) * mask).sum() / count;
}

}  // namespace featurebooster
