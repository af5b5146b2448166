// The trainer's LibTorch model and loss: equal to the native engine, correct gradients, learns.
#include <torch/torch.h>

#include <Eigen/LU>
#include <random>

#include "fastap.hpp"
#include "featurebooster/featurebooster.hpp"
#include "teacher.hpp"
#include "test_support.hpp"
#include "torch_model.hpp"
#include "training_data.hpp"
#include "warm_start.hpp"

namespace fb = featurebooster;

namespace {

torch::Tensor to_torch(const fb::RowMatrixXf& m) {
  return torch::from_blob(const_cast<float*>(m.data()), {m.rows(), m.cols()}, torch::kFloat32)
      .clone();
}

void expect_torch_equals_native(const fb::ModelConfig& c) {
  torch::manual_seed(0);
  const fb::TensorMap w = fb::random_weights(c, 5);
  fb::TorchBooster model(c);
  model->import_tensors(w);
  const fb::RowMatrixXf g = fbtest::gaussian_matrix(300, c.keypoint_dim, 1, 0.5F);
  const fb::RowMatrixXf d = fbtest::gaussian_matrix(300, c.descriptor_dim, 2, 0.2F);
  const fb::RowMatrixXf native = fb::Booster::from_tensors(c, w).boost(g, d);
  torch::NoGradGuard no_grad;
  const torch::Tensor out = model->forward(to_torch(g), to_torch(d)).contiguous();
  const fb::RowMatrixXf ours =
      Eigen::Map<const fb::RowMatrixXf>(out.data_ptr<float>(), out.size(0), out.size(1));
  const float diff = (ours - native).cwiseAbs().maxCoeff();
  EXPECT_LE(diff, 1e-5F) << c.name;
  // Export goes back to the native engine unchanged.
  EXPECT_EQ(fb::Booster::from_tensors(c, model->export_tensors()).boost(g, d), native);
}

}  // namespace

TEST(TorchModel, PublishedConfigurationsEqualTheNativeEngine) {
  torch::set_num_threads(2);
  for (const char* name : {"SIFT+Boost-F", "SIFT+Boost-B", "ORB+Boost-B", "ORB+Boost-B512"})
    expect_torch_equals_native(fb::registry_model(name));
  fb::ModelConfig mha = fb::registry_model("SIFT+Boost-F");
  mha.attention = fb::Attention::kMultiHead;
  mha.attentional_layers = 2;
  expect_torch_equals_native(mha);
  fb::ModelConfig weighted = fb::registry_model("SIFT+Boost-F");
  weighted.append_input_weight = 1.5F;
  weighted.output_dim = 256;
  expect_torch_equals_native(weighted);
}

TEST(TorchModel, RelaxedHammingAddsTheAppendedInputBits) {
  fb::ModelConfig c = fb::registry_model("ORB+Boost-B512");
  c.attentional_layers = 1;
  fb::TorchBooster model(c);
  model->import_tensors(fb::random_weights(c, 6));
  const torch::Tensor g1 = to_torch(fbtest::gaussian_matrix(30, 4, 1, 0.5F));
  const torch::Tensor g2 = to_torch(fbtest::gaussian_matrix(20, 4, 2, 0.5F));
  const torch::Tensor d1 = torch::sign(to_torch(fbtest::gaussian_matrix(30, 256, 3, 1.0F)));
  const torch::Tensor d2 = torch::sign(to_torch(fbtest::gaussian_matrix(20, 256, 4, 1.0F)));
  torch::NoGradGuard no_grad;
  // Sharp signs: the Hamming distance of forward()'s 512 bits, the network's and the input's.
  const torch::Tensor hamming =
      fb::binary_distances(model->forward(g1, d1), model->forward(g2, d2));
  EXPECT_TRUE(torch::allclose(fb::relaxed_hamming(model, g1, d1, g2, d2, 1e7), hamming, 0.0, 1e-3));
  // The input's part is exact at any sharpness: the relaxed network distances plus it.
  const torch::Tensor soft = fb::relaxed_hamming(model, g1, d1, g2, d2, 0.5);
  const torch::Tensor network =
      fb::annealed_binary_distances(model->projection(g1, d1), model->projection(g2, d2), 0.5);
  EXPECT_TRUE(torch::allclose(soft - network, fb::binary_distances(d1, d2), 0.0, 1e-3));
}

TEST(TorchModel, ProjectionIsTheOutputBeforeTheLastActivation) {
  const fb::ModelConfig c = fb::registry_model("ORB+Boost-B");
  fb::TorchBooster model(c);
  model->import_tensors(fb::random_weights(c, 3));
  const torch::Tensor g = to_torch(fbtest::gaussian_matrix(50, c.keypoint_dim, 1, 0.5F));
  const torch::Tensor d = to_torch(fbtest::gaussian_matrix(50, c.descriptor_dim, 2, 0.2F));
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(torch::allclose(torch::tanh(model->projection(g, d)), model->forward(g, d)));
}

TEST(TorchModel, ParameterNamesAreTheAuthorsStateDict) {
  fb::TorchBooster model(fb::registry_model("SIFT+Boost-F"));
  const fb::TensorMap exported = model->export_tensors();
  const fb::TensorMap expected = fb::random_weights(fb::registry_model("SIFT+Boost-F"), 0);
  ASSERT_EQ(exported.size(), expected.size());
  for (const auto& [name, t] : expected) {
    ASSERT_EQ(exported.count(name), 1U) << name;
    EXPECT_EQ(exported.at(name).shape, t.shape) << name;
  }
  fb::TensorMap wrong = expected;
  wrong.erase("final_proj.bias");
  EXPECT_THROW(model->import_tensors(wrong), fb::Error);
}

TEST(FastAp, PerfectAndReversedRankingsGiveKnownAp) {
  // Two positives at distance 0, two negatives at the far end: AP 1. Reversed: low AP.
  const torch::Tensor labels = torch::tensor({{1, 1, 0, 0}});
  const auto perfect =
      fb::fastap(torch::tensor({{0.0, 0.0, 4.0, 4.0}}, torch::kFloat64), labels, 4.0);
  EXPECT_NEAR(perfect.ap.item<double>(), 1.0, 1e-9);
  const auto reversed =
      fb::fastap(torch::tensor({{4.0, 4.0, 0.0, 0.0}}, torch::kFloat64), labels, 4.0);
  EXPECT_NEAR(reversed.ap.item<double>(), 0.5, 1e-9);  // both positives ranked after both negatives
  const auto none =
      fb::fastap(torch::tensor({{1.0, 2.0}}, torch::kFloat64), torch::tensor({{0, -1}}), 4.0);
  EXPECT_FALSE(none.valid.item<bool>());
}

TEST(FastAp, BothWaysAddsTheSecondImagesQueries) {
  torch::manual_seed(6);
  const torch::Tensor d = torch::rand({3, 5}, torch::kFloat64) * 4.0;
  torch::Tensor labels = torch::zeros({3, 5}, torch::kLong);
  labels[0][4] = 1;  // keypoint 4 of the second image: a positive of query 0 only
  labels[2][1] = -1;
  const auto one_way = fb::pair_fastap(d, labels, 4.0, 10, false);
  EXPECT_TRUE(torch::equal(one_way.ap, fb::fastap(d, labels, 4.0).ap));
  const auto both = fb::pair_fastap(d, labels, 4.0, 10, true);
  ASSERT_EQ(both.ap.size(0), 8);
  EXPECT_TRUE(torch::equal(both.ap.slice(0, 0, 3), one_way.ap));
  // Second-image queries: only keypoint 4 has a positive (first-image keypoint 0).
  const std::vector<bool> valid = {true, false, false, false, false, false, false, true};
  for (int q = 0; q < 8; ++q) EXPECT_EQ(both.valid[q].item<bool>(), valid[q]) << q;
  const torch::Tensor column = d.select(1, 4).unsqueeze(0);
  EXPECT_NEAR(both.ap[7].item<double>(),
              fb::fastap(column, torch::tensor({{1, 0, 0}}), 4.0).ap.item<double>(), 1e-12);
}

// One hard query (AP 0.001 where the original had 0.5) dominates the paper's per-query term;
// the pair term compares the mean APs. The third query is not valid for the boosted side.
TEST(FastAp, PairBoostTermComparesMeanAps) {
  const fb::FastApResult boosted{torch::tensor({0.5, 0.001, 0.9}),
                                 torch::tensor({true, true, false})};
  const fb::FastApResult original{torch::tensor({0.6, 0.5, 0.1}),
                                  torch::tensor({true, true, true})};
  const double one_minus_ap = (0.5 + 0.999) / 2.0;
  EXPECT_NEAR(fb::booster_loss(boosted, original, 10.0).item<double>(),
              one_minus_ap + 10.0 * ((0.6 / 0.5 - 1.0) + (0.5 / 0.001 - 1.0)) / 2.0, 1e-3);
  EXPECT_NEAR(fb::booster_loss(boosted, original, 10.0, fb::BoostTerm::kPair).item<double>(),
              one_minus_ap + 10.0 * (0.55 / 0.2505 - 1.0), 1e-4);
  // Not worse on average: no boost term, whatever one query does.
  const fb::FastApResult better{torch::tensor({0.95, 0.3, 0.0}), torch::tensor({true, true, true})};
  EXPECT_NEAR(fb::booster_loss(better, original, 10.0, fb::BoostTerm::kPair).item<double>(),
              (0.05 + 0.7 + 1.0) / 3.0, 1e-5);
}

TEST(TrainingData, LabelsFollowTheReprojectionError) {
  fb::RowMatrixXf first(3, 2), second(3, 2);
  first << 0, 0, 10, 0, 20, 0;
  second << 0, 0, 5, 0, 20, 0;
  const Eigen::Matrix3d identity = Eigen::Matrix3d::Identity();
  Eigen::MatrixXi paper(3, 3), no_band(3, 3);
  paper << 1, -1, 0, -1, -1, -1, 0, -1, 1;  // errors 5, 10 and 15 px are ignored
  no_band << 1, 0, 0, 0, 0, 0, 0, 0, 1;
  EXPECT_EQ(fb::homography_labels(first, second, identity), paper);
  EXPECT_EQ(fb::homography_labels(first, second, identity, 3.0, 3.0), no_band);
}

// With every other change off, shading scales a flat grey view by a smooth gain: darker and
// lighter regions, no jumps, and the same warp as without it.
TEST(TrainingData, ShadingIsASmoothGainAcrossTheView) {
  const cv::Mat grey(600, 600, CV_8U, cv::Scalar(128));
  fb::PairSampling plain;
  plain.photometric = 0.0;
  fb::PairSampling shaded = plain;
  shaded.shading = 0.6;
  std::mt19937 a(3), b(3);
  const fb::WarpedPair p = fb::make_warped_pair(grey, plain, a);
  const fb::WarpedPair q = fb::make_warped_pair(grey, shaded, b);
  EXPECT_EQ(p.homography, q.homography);
  EXPECT_EQ(cv::countNonZero(p.first != 128), 0);
  double lo = 0, hi = 0;
  cv::minMaxLoc(q.first, &lo, &hi);
  EXPECT_LT(lo, 110);
  EXPECT_GT(hi, 140);
  cv::Mat step;
  const int w = q.first.cols;
  cv::absdiff(q.first.colRange(1, w), q.first.colRange(0, w - 1), step);
  cv::minMaxLoc(step, nullptr, &hi);
  EXPECT_LE(hi, 12);
}

TEST(FastAp, UnmatchedPenaltyPushesKeypointsWithoutCorrespondence) {
  const torch::Tensor d = torch::tensor({{0.1, 0.4, 0.9}, {0.2, 0.7, 0.6}}, torch::kFloat64);
  const torch::Tensor labels = torch::tensor({{1, 0, 0}, {0, 0, 0}});
  // Row 1 alone: max(0, 0.5 - 0.2). Both ways adds columns 1 and 2: 0.5 - 0.4 and nothing.
  EXPECT_NEAR(fb::unmatched_penalty(d, labels, 0.5, false).item<double>(), 0.3, 1e-12);
  EXPECT_NEAR(fb::unmatched_penalty(d, labels, 0.5, true).item<double>(), 0.4 / 3.0, 1e-12);
  EXPECT_EQ(fb::unmatched_penalty(d, torch::ones({2, 3}), 0.5, true).item<double>(), 0.0);
}

TEST(FastAp, MatchingNceIsTheSoftmaxMassOnTheCorrespondences) {
  const torch::Tensor d = torch::tensor({{0.0, 2.0, 4.0}, {2.0, 0.0, 1.0}}, torch::kFloat64);
  const torch::Tensor labels = torch::tensor({{1, 0, -1}, {0, 0, 0}});
  // Temperature 0.25 of 4: logits -d. Row 0 (entry 2 ignored): -log(1 / (1 + e^-2)); row 1 has
  // no positive. Column 0: -log(1 / (1 + e^-2)); columns 1 and 2 have none.
  const double expected = std::log(1.0 + std::exp(-2.0));
  EXPECT_NEAR(fb::matching_nce(d, labels, 4.0, 0.25).item<double>(), expected, 1e-12);
  EXPECT_EQ(fb::matching_nce(d, torch::zeros({2, 3}, torch::kLong), 4.0, 0.25).item<double>(), 0.0);
  // Rows and columns without a positive are left out before the log, not after: no NaN.
  const torch::Tensor x = d.clone().requires_grad_(true);
  fb::matching_nce(x, labels, 4.0, 0.25).backward();
  EXPECT_TRUE(torch::isfinite(x.grad()).all().item<bool>());
  EXPECT_GT(x.grad().abs().sum().item<double>(), 0.0);
}

TEST(FastAp, MutualPrecisionIsTheDualSoftmaxShareOnTheCorrespondences) {
  const torch::Tensor d = torch::tensor({{0.0, 2.0}, {2.0, 0.0}}, torch::kFloat64);
  // Temperature 0.25 of 4: logits -d. Every row's and column's softmax is (q, 1 - q), so P has q^2
  // on the diagonal and (1 - q)^2 off it; only entry (0, 0) is a correspondence.
  const double q = 1.0 / (1.0 + std::exp(-2.0));
  const double share = q * q / (2.0 * q * q + 2.0 * (1.0 - q) * (1.0 - q));
  const torch::Tensor labels = torch::tensor({{1, 0}, {0, 0}});
  EXPECT_NEAR(fb::mutual_precision_loss(d, labels, 4.0, 0.25).item<double>(), 1.0 - share, 1e-12);
  // Ignoring entry (1, 1) leaves a single candidate in row and column 1: P(1, 1) drops out and
  // P(0, 1) = P(1, 0) = 1 - q.
  const torch::Tensor ignored = torch::tensor({{1, 0}, {0, -1}});
  const double kept = q * q / (q * q + 2.0 * (1.0 - q));
  EXPECT_NEAR(fb::mutual_precision_loss(d, ignored, 4.0, 0.25).item<double>(), 1.0 - kept, 1e-12);
  // The false matches alone: entries (0, 1), (1, 0) and (1, 1), over 2 keypoints per image.
  EXPECT_NEAR(fb::mutual_false_matches(d, labels, 4.0, 0.25).item<double>(),
              (2.0 * (1.0 - q) * (1.0 - q) + q * q) / 2.0, 1e-12);
  // A wrong mutual match pushed apart raises the share; an all-ignored row gives no NaN.
  const torch::Tensor wrong = torch::tensor({{0.0, 2.0}, {2.0, 1.0}}, torch::kFloat64);
  EXPECT_LT(fb::mutual_precision_loss(wrong, labels, 4.0, 0.25).item<double>(), 1.0 - share);
  const torch::Tensor x = d.clone().requires_grad_(true);
  fb::mutual_precision_loss(x, torch::tensor({{1, 0}, {-1, -1}}), 4.0, 0.25).backward();
  EXPECT_TRUE(torch::isfinite(x.grad()).all().item<bool>());
}

TEST(FastAp, DistillationIsTheKlDivergenceFromTheTeachersSoftmax) {
  const torch::Tensor teacher = torch::tensor({{0.0, 2.0}, {3.0, 1.0}}, torch::kFloat64);
  EXPECT_NEAR(fb::distillation_kl(teacher, teacher, 4.0, 0.25).item<double>(), 0.0, 1e-12);
  // Temperature 0.25 of 4: logits -d. Row 0 teacher (1, e^-2) / z, student uniform: KL =
  // sum p log(2 p), and the same for every row and column of this symmetric teacher.
  const torch::Tensor student = torch::tensor({{1.0, 1.0}, {1.0, 1.0}}, torch::kFloat64);
  const double p = 1.0 / (1.0 + std::exp(-2.0));
  const double kl = p * std::log(2.0 * p) + (1.0 - p) * std::log(2.0 * (1.0 - p));
  const torch::Tensor square = torch::tensor({{0.0, 2.0}, {2.0, 0.0}}, torch::kFloat64);
  EXPECT_NEAR(fb::distillation_kl(student, square, 4.0, 0.25).item<double>(), kl, 1e-12);
  // The teacher is a constant: only the student's distances get a gradient.
  const torch::Tensor x = student.clone().requires_grad_(true);
  const torch::Tensor t = teacher.clone().requires_grad_(true);
  fb::distillation_kl(x, t, 4.0, 0.25).backward();
  EXPECT_GT(x.grad().abs().sum().item<double>(), 0.0);
  EXPECT_FALSE(t.grad().defined());
}

TEST(FastAp, ExpectedHammingIsWhatSignRandomProjectionsGive) {
  torch::manual_seed(6);
  const auto unit = [](const torch::Tensor& m) {
    return torch::nn::functional::normalize(m,
                                            torch::nn::functional::NormalizeFuncOptions().dim(1));
  };
  const torch::Tensor a = unit(torch::randn({4, 16}, torch::kFloat64));
  const torch::Tensor b = unit(a + 0.8 * torch::randn({4, 16}, torch::kFloat64));
  const torch::Tensor expected = fb::expected_hamming(a, b, 256);
  EXPECT_NEAR(fb::expected_hamming(a, a, 256).diagonal().abs().max().item<double>(), 0.0, 1e-4);
  EXPECT_NEAR(fb::expected_hamming(a, -a, 256).diagonal().min().item<double>(), 256.0, 1e-4);
  // 256 000 Gaussian hyperplanes, read as 1000 hashes of 256 bits.
  const torch::Tensor r = torch::randn({16, 256000}, torch::kFloat64);
  const torch::Tensor differ =
      (torch::sign(torch::matmul(a, r)).unsqueeze(1) != torch::sign(torch::matmul(b, r)))
          .to(torch::kFloat64);
  const torch::Tensor measured = differ.sum(-1) / 1000.0;
  EXPECT_LT((measured - expected).abs().max().item<double>(), 1.5);
}

TEST(FastAp, AnnealedSignsGoFromTheFloatDistanceToTheHammingDistance) {
  torch::manual_seed(8);
  const torch::Tensor za = torch::randn({5, 64}, torch::kFloat64);
  const torch::Tensor zb = za + 0.7 * torch::randn({5, 64}, torch::kFloat64);
  // Sharp: the Hamming distance of the signs, as the straight-through forward pass gives.
  EXPECT_TRUE(torch::allclose(fb::annealed_binary_distances(za, zb, 1e7),
                              fb::binary_distances(torch::tanh(za), torch::tanh(zb)), 0.0, 1e-6));
  // Soft: the float distance of the unit projections, on the bits' scale (64 / 4).
  const auto unit = [](const torch::Tensor& m) {
    return torch::nn::functional::normalize(m,
                                            torch::nn::functional::NormalizeFuncOptions().dim(1));
  };
  EXPECT_TRUE(torch::allclose(fb::annealed_binary_distances(za, zb, 1e-4),
                              16.0 * fb::float_distances(unit(za), unit(zb)), 0.0, 1e-4));
  // A projection's scale does not change it (the sharpness is relative to each row's rms).
  EXPECT_TRUE(torch::allclose(fb::annealed_binary_distances(3.0 * za, zb, 2.0),
                              fb::annealed_binary_distances(za, zb, 2.0), 0.0, 1e-9));
  const torch::Tensor z = za.clone().requires_grad_(true);
  fb::annealed_binary_distances(z, zb, 2.0).sum().backward();
  EXPECT_GT(z.grad().abs().sum().item<double>(), 0.0);
}

TEST(FastAp, HistogramsAreTheTriangularKernels) {
  // The definition: every distance weighted by each bin's triangular kernel (the paper's 10
  // bins, and the 40 that the shipped SIFT models train with).
  torch::manual_seed(4);
  const torch::Tensor d = torch::rand({5, 40}, torch::kFloat64) * 4.0;
  const torch::Tensor labels = torch::randint(-1, 2, {5, 40});
  for (const int64_t bins : {10, 40}) {
    const torch::Tensor centres = torch::linspace(0.0, 4.0, bins, torch::kFloat64);
    const double width = 4.0 / static_cast<double>(bins - 1);
    const torch::Tensor pulse = torch::relu(1.0 - (d.unsqueeze(-1) - centres).abs() / width);
    const torch::Tensor pos = (labels == 1).to(torch::kFloat64).unsqueeze(-1);
    const torch::Tensor all = pos + (labels == 0).to(torch::kFloat64).unsqueeze(-1);
    const torch::Tensor h_pos = (pulse * pos).sum(1), h_all = (pulse * all).sum(1);
    const torch::Tensor ap = (h_pos * h_pos.cumsum(1) / h_all.cumsum(1).clamp_min(1e-8)).sum(1) /
                             pos.sum({1, 2}).clamp_min(1.0);
    EXPECT_LT((fb::fastap(d, labels, 4.0, bins).ap - ap).abs().max().item<double>(), 1e-12)
        << bins << " bins";
  }
}

TEST(FastAp, GradientMatchesFiniteDifferences) {
  torch::manual_seed(3);
  const torch::Tensor d0 = torch::rand({3, 12}, torch::kFloat64) * 3.9 + 0.05;
  torch::Tensor labels = torch::randint(0, 2, {3, 12});
  labels.index_put_({torch::indexing::Slice(), 0}, 1);
  labels.index_put_({0, 5}, -1);
  const torch::Tensor original = fb::fastap(d0 + 0.3, labels, 4.0).ap.detach();
  // The paper's loss and the optional matching term, whose masked rows must not leak NaNs.
  auto loss_of = [&](const torch::Tensor& d) {
    fb::FastApResult o{original, torch::ones({3}, torch::kBool)};
    return fb::booster_loss(fb::fastap(d, labels, 4.0), o, 10.0) +
           fb::matching_nce(d, labels, 4.0, 0.1) + fb::distillation_kl(d, d0.flip(1), 4.0, 0.1) +
           fb::mutual_precision_loss(d, labels, 4.0, 0.1) +
           fb::mutual_false_matches(d, labels, 4.0, 0.1);
  };
  torch::Tensor d = d0.clone().requires_grad_(true);
  loss_of(d).backward();
  const torch::Tensor& analytic = d.grad();
  const double eps = 1e-6;
  double worst = 0.0;
  for (int64_t i = 0; i < d0.numel(); ++i) {
    torch::Tensor plus = d0.clone(), minus = d0.clone();
    plus.view(-1)[i] += eps;
    minus.view(-1)[i] -= eps;
    const double numeric =
        (loss_of(plus).item<double>() - loss_of(minus).item<double>()) / (2 * eps);
    worst = std::max(worst, std::abs(numeric - analytic.view(-1)[i].item<double>()));
  }
  EXPECT_LT(worst, 1e-5);
  EXPECT_GT(analytic.abs().sum().item<double>(), 0.0);
}

TEST(TorchTraining, TinyRunOverfitsAFixedPair) {
  torch::manual_seed(0);
  torch::set_num_threads(2);
  fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  c.attentional_layers = 1;
  fb::TorchBooster model(c);
  model->import_tensors(fb::random_weights(c, 1));
  // A pair: image 2 sees image 1's keypoints with noisy, distorted descriptors.
  const int64_t n = 48;
  const torch::Tensor g1 = torch::rand({n, 4}) - 0.5;
  const torch::Tensor g2 = g1 + 0.01 * torch::randn({n, 4});
  const torch::Tensor d1 = torch::nn::functional::normalize(
      torch::rand({n, 128}), torch::nn::functional::NormalizeFuncOptions().dim(1));
  const torch::Tensor d2 = torch::nn::functional::normalize(
      d1 + 0.06 * torch::randn({n, 128}), torch::nn::functional::NormalizeFuncOptions().dim(1));
  const torch::Tensor labels = torch::eye(n, torch::kLong);
  const auto original = fb::fastap(fb::float_distances(d1, d2), labels, 4.0);
  torch::optim::AdamW optimiser(model->parameters(), torch::optim::AdamWOptions(1e-3));
  double first = 0.0, last = 0.0;
  for (int step = 0; step < 30; ++step) {
    const torch::Tensor loss = fb::booster_loss(
        fb::fastap(fb::float_distances(model->forward(g1, d1), model->forward(g2, d2)), labels,
                   4.0),
        original);
    optimiser.zero_grad();
    loss.backward();
    optimiser.step();
    if (step == 0) first = loss.item<double>();
    last = loss.item<double>();
  }
  std::cout << "[ train ] loss " << first << " -> " << last << '\n';
  EXPECT_LT(last, 0.5 * first);
}

// The output is d minus its centred component along the carrier w, renormalised.
TEST(WarmStart, FloatSiftStartsAsTheRawDescriptorUpToTheCarrier) {
  const fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  const fb::RowMatrixXf g = fbtest::gaussian_matrix(50, 4, 1, 0.5F);
  fb::RowMatrixXf d = fbtest::gaussian_matrix(50, 128, 2, 0.2F).cwiseAbs();
  d.rowwise().normalize();
  const fb::RowMatrixXf sample = fbtest::gaussian_matrix(500, 128, 4, 0.2F).cwiseAbs();
  const Eigen::VectorXf w = fb::least_varying_direction(sample, 128);
  EXPECT_NEAR(w.norm(), 1.0F, 1e-5F);
  EXPECT_NEAR(w.sum(), 0.0F, 1e-4F);
  const fb::RowMatrixXf out =
      fb::Booster::from_tensors(c, fb::raw_descriptor_start(c, 3, sample)).boost(g, d);
  const fb::RowMatrixXf centred = d.colwise() - d.rowwise().mean();
  const Eigen::VectorXf along = centred * w;
  const Eigen::VectorXf back = Eigen::VectorXf::Constant(128, 1.0F / std::sqrt(128.0F)) - w;
  fb::RowMatrixXf expected = d + along * back.transpose();
  expected.rowwise().normalize();
  EXPECT_LE((out - expected).cwiseAbs().maxCoeff(), 1e-5F);
  // Without the carrier the start would be the centred descriptor, much further from d.
  EXPECT_LE((out - d).cwiseAbs().maxCoeff(),
            0.5F * (centred.rowwise().normalized() - d).cwiseAbs().maxCoeff());
}

// Two ReLU units per channel approximate sqrt: the start is (nearly) RootSIFT, not the raw SIFT.
TEST(WarmStart, SquareRootStartIsCloseToTheRootDescriptor) {
  const fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  const fb::RowMatrixXf g = fbtest::gaussian_matrix(50, 4, 1, 0.5F);
  fb::RowMatrixXf d = fbtest::gaussian_matrix(50, 128, 2, 0.2F).cwiseAbs();
  d.rowwise().normalize();
  fb::RowMatrixXf sample = fbtest::gaussian_matrix(500, 128, 4, 0.2F).cwiseAbs();
  sample.rowwise().normalize();
  const fb::RowMatrixXf out =
      fb::Booster::from_tensors(c,
                                fb::raw_descriptor_start(c, 3, sample, fb::RawMapping::kSquareRoot))
          .boost(g, d);
  const fb::RowMatrixXf root = d.cwiseSqrt().rowwise().normalized();
  const Eigen::VectorXf to_root = out.cwiseProduct(root).rowwise().sum();
  const Eigen::VectorXf raw_to_root = d.cwiseProduct(root).rowwise().sum();
  // Each output's cosine gap to its RootSIFT, against the raw descriptor's.
  const Eigen::ArrayXf gap_ratio = (1.0F - to_root.array()) / (1.0F - raw_to_root.array());
  std::cout << "[ sqrt ] cosine to RootSIFT at least " << to_root.minCoeff()
            << ", raw SIFT's at least " << raw_to_root.minCoeff() << ", gap ratio at most "
            << gap_ratio.maxCoeff() << '\n';
  EXPECT_LT(gap_ratio.maxCoeff(), 0.5F);
}

TEST(WarmStart, SquareRootStartRefusesWhatItCannotExpress) {
  const fb::RowMatrixXf sample = fbtest::gaussian_matrix(100, 256, 4, 1.0F).array().sign().matrix();
  EXPECT_THROW(fb::raw_descriptor_start(fb::registry_model("ORB+Boost-B"), 0, sample,
                                        fb::RawMapping::kSquareRoot),
               fb::Error);
  EXPECT_THROW(fb::raw_descriptor_start(fb::registry_model("SIFT+Boost-F"), 0, fb::RowMatrixXf(),
                                        fb::RawMapping::kSquareRoot),
               fb::Error);
}

TEST(WarmStart, LeastVaryingDirectionFindsTheQuietAxis) {
  // Rows vary along every axis but the difference of axes 0 and 1.
  fb::RowMatrixXf sample = fbtest::gaussian_matrix(400, 8, 5, 1.0F);
  sample.col(1) = sample.col(0);
  const Eigen::VectorXf w = fb::least_varying_direction(sample, 8);
  EXPECT_NEAR(std::abs(w[0] - w[1]) / std::sqrt(2.0F), 1.0F, 1e-3F);
}

TEST(WarmStart, OrbStartsWithItsOwnBits) {
  const fb::ModelConfig c = fb::registry_model("ORB+Boost-B");
  const fb::RowMatrixXf g = fbtest::gaussian_matrix(50, 4, 1, 0.5F);
  const fb::RowMatrixXf d = fbtest::gaussian_matrix(50, 256, 2, 1.0F).array().sign().matrix();
  const fb::Booster booster = fb::Booster::from_tensors(c, fb::raw_descriptor_start(c, 3));
  EXPECT_EQ(fb::pack_signs(booster.boost(g, d)), fb::pack_signs(d));
}

// Every trunk tensor is the float model's; final_proj = R W and its bias R b for R two blocks of
// orthonormal rows, so the start's bits are the signs of the float model's descriptors projected by
// R.
TEST(WarmStart, BinaryStartIsASignProjectionOfAFloatModel) {
  const fb::ModelConfig f = fb::registry_model("SIFT+Boost-F");
  const fb::ModelConfig b = fb::registry_model("SIFT+Boost-B");
  const fb::TensorMap float_tensors = fb::random_weights(f, 7);
  const fb::TensorMap t = fb::binary_start_from_float(b, f, float_tensors, 3);
  for (const auto& [name, tensor] : t) {
    if (name.rfind("final_proj.", 0) != 0) EXPECT_EQ(tensor.data, float_tensors.at(name).data);
  }
  const auto matrix = [](const fb::Tensor& m) {
    return Eigen::Map<const fb::RowMatrixXf>(m.data.data(), m.shape[0], m.shape[1]);
  };
  const fb::RowMatrixXf w = matrix(float_tensors.at("final_proj.weight"));
  const fb::RowMatrixXf r = matrix(t.at("final_proj.weight")) * w.inverse();
  ASSERT_EQ(r.rows(), 256);
  EXPECT_LE((r.rowwise().norm().array() - 1.0F).abs().maxCoeff(), 1e-3F);
  for (const Eigen::Index first : {0, 128}) {  // two blocks of orthonormal rows
    const fb::RowMatrixXf block = r.middleRows(first, 128);
    EXPECT_LE(
        (block * block.transpose() - fb::RowMatrixXf::Identity(128, 128)).cwiseAbs().maxCoeff(),
        1e-2F);
  }
  const Eigen::Map<const Eigen::VectorXf> bias(float_tensors.at("final_proj.bias").data.data(),
                                               128);
  const Eigen::Map<const Eigen::VectorXf> projected(t.at("final_proj.bias").data.data(), 256);
  EXPECT_LE((r * bias - projected).cwiseAbs().maxCoeff(), 1e-4F);

  const fb::RowMatrixXf g = fbtest::gaussian_matrix(60, 4, 1, 0.5F);
  fb::RowMatrixXf d = fbtest::gaussian_matrix(60, 128, 2, 0.2F).cwiseAbs();
  d.rowwise().normalize();
  const fb::RowMatrixXf floats = fb::Booster::from_tensors(f, float_tensors).boost(g, d);
  const fb::RowMatrixXf boosted = fb::Booster::from_tensors(b, t).boost(g, d);
  EXPECT_GE(fbtest::sign_agreement(boosted, floats * r.transpose()), 0.999);
}

TEST(TorchModel, ProjectionOnlyTrainingLeavesTheTrunkAsItWas) {
  const fb::ModelConfig c = fb::registry_model("SIFT+Boost-B");
  fb::TorchBooster model(c);
  const fb::TensorMap before = fb::random_weights(c, 2);
  model->import_tensors(before);
  const std::vector<torch::Tensor> trained = fb::trainable_parameters(model, true);
  ASSERT_EQ(trained.size(), 2U);  // final_proj's weight and bias
  torch::optim::AdamW optimiser(trained, torch::optim::AdamWOptions(1e-2));
  const fb::RowMatrixXf g = fbtest::gaussian_matrix(40, 4, 1, 0.5F);
  const fb::RowMatrixXf d = fbtest::gaussian_matrix(40, 128, 2, 0.2F);
  for (int step = 0; step < 3; ++step) {
    optimiser.zero_grad();
    model->forward(to_torch(g), to_torch(d)).sum().backward();
    optimiser.step();
  }
  for (const auto& [name, tensor] : model->export_tensors()) {
    const bool projection = name.rfind("final_proj.", 0) == 0;
    EXPECT_EQ(tensor.data == before.at(name).data, !projection) << name;
  }
  EXPECT_EQ(fb::trainable_parameters(model, false).size(), model->parameters().size());
  EXPECT_TRUE(model->parameters().front().requires_grad());
}

TEST(Distillation, FloatTeacherGivesDistancesOnTheStudentsScale) {
  const fb::ModelConfig f = fb::registry_model("SIFT+Boost-F");
  const fb::LoadedModel loaded{f, fb::random_weights(f, 4), ""};
  fb::TorchBooster model(f);
  model->import_tensors(loaded.tensors);
  const torch::Tensor g1 = to_torch(fbtest::gaussian_matrix(30, 4, 1, 0.5F));
  const torch::Tensor g2 = to_torch(fbtest::gaussian_matrix(20, 4, 2, 0.5F));
  const torch::Tensor d1 = to_torch(fbtest::gaussian_matrix(30, 128, 3, 0.2F));
  const torch::Tensor d2 = to_torch(fbtest::gaussian_matrix(20, 128, 4, 0.2F));
  const torch::NoGradGuard no_grad;
  const torch::Tensor a = model->forward(g1, d1), b = model->forward(g2, d2);
  fb::DistillationTeacher for_binary(loaded, fb::registry_model("SIFT+Boost-B"));
  EXPECT_TRUE(torch::allclose(for_binary.distances(g1, d1, g2, d2), fb::expected_hamming(a, b, 256),
                              1e-5, 1e-4));
  fb::DistillationTeacher for_float(loaded, f);
  EXPECT_TRUE(
      torch::allclose(for_float.distances(g1, d1, g2, d2), fb::float_distances(a, b), 1e-5, 1e-6));
}

TEST(Distillation, TeacherOfOtherFeaturesIsRefused) {
  const fb::ModelConfig orb = fb::registry_model("ORB+Boost-B");
  const fb::ModelConfig b = fb::registry_model("SIFT+Boost-B");
  EXPECT_THROW(fb::DistillationTeacher(fb::LoadedModel{orb, fb::random_weights(orb, 1), ""}, b),
               fb::Error);
  EXPECT_THROW(fb::DistillationTeacher(fb::LoadedModel{b, fb::random_weights(b, 1), ""},
                                       fb::registry_model("SIFT+Boost-F")),
               fb::Error);
}

TEST(WarmStart, BinaryStartRefusesAnotherTrunk) {
  const fb::ModelConfig orb = fb::registry_model("ORB+Boost-B");
  const fb::ModelConfig f = fb::registry_model("SIFT+Boost-F");
  const fb::ModelConfig b = fb::registry_model("SIFT+Boost-B");
  EXPECT_THROW(fb::binary_start_from_float(orb, f, fb::random_weights(f, 1), 0), fb::Error);
  EXPECT_THROW(fb::binary_start_from_float(b, b, fb::random_weights(b, 1), 0), fb::Error);
}
