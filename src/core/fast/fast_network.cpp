#include "fast/fast_network.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>

#include "fast/elementwise.hpp"
#include "featurebooster/core/error.hpp"
#include "parallel.hpp"

namespace featurebooster::fast {
namespace {

const Tensor& tensor(const TensorMap& t, const std::string& name) {
  const auto it = t.find(name);
  if (it == t.end()) throw Error("weights lack tensor '" + name + "'");
  return it->second;
}

PackedLinear linear_of(const TensorMap& t, const std::string& prefix, Precision precision) {
  const Tensor& w = tensor(t, prefix + ".weight");
  return pack_linear(w.data.data(), tensor(t, prefix + ".bias").data.data(),
                     static_cast<int>(w.shape[0]), static_cast<int>(w.shape[1]), precision);
}

// query, key and value as one linear of 3x the width: their shared input is read (and, for
// reduced precision, converted) once per row block instead of three times. For linear_aft()
// the outputs go in aft_output_order().
PackedLinear fused_linear_of(const TensorMap& t, const std::vector<std::string>& prefixes,
                             Precision precision, bool aft_order) {
  std::vector<float> weight, bias;
  int out = 0;
  int in = 0;
  for (const auto& prefix : prefixes) {
    const Tensor& w = tensor(t, prefix + ".weight");
    const Tensor& b = tensor(t, prefix + ".bias");
    weight.insert(weight.end(), w.data.begin(), w.data.end());
    bias.insert(bias.end(), b.data.begin(), b.data.end());
    out += static_cast<int>(w.shape[0]);
    in = static_cast<int>(w.shape[1]);
  }
  if (aft_order) {
    std::vector<float> ordered_weight, ordered_bias;
    for (const int o : aft_output_order(out / 3)) {
      const auto row = weight.begin() + static_cast<std::ptrdiff_t>(o) * in;
      ordered_weight.insert(ordered_weight.end(), row, row + in);
      ordered_bias.push_back(bias[o]);
    }
    weight.swap(ordered_weight);
    bias.swap(ordered_bias);
  }
  return pack_linear(weight.data(), bias.data(), out, in, precision);
}

// `first` is the first layer's precision, `precision` the others'.
std::vector<PackedLinear> mlp_of(const TensorMap& t, const std::string& prefix,
                                 std::size_t linear_layers, Precision first, Precision precision) {
  std::vector<PackedLinear> m;
  for (std::size_t i = 0; i < linear_layers; ++i)
    m.push_back(linear_of(t, prefix + "." + std::to_string(2 * i), i == 0 ? first : precision));
  return m;
}

int widest(const std::vector<PackedLinear>& layers) {
  int w = 0;
  for (const auto& l : layers) w = std::max(w, l.out);
  return w;
}

}  // namespace

// Per-thread buffers of one tile, grown on first use and reused by later calls.
struct FastNetwork::Scratch {
  std::vector<float> a, b, qkv;
  PackedLinear pooled_proj;          // proj diag(pooled) of one layer of one boost
  std::uint64_t pooled_proj_of = 0;  // which: the count of layers run when it was made
  void reserve(std::size_t hidden, std::size_t dim) {
    if (a.size() < hidden) a.resize(hidden), b.resize(hidden);
    if (qkv.size() < 3 * dim) qkv.resize(3 * dim);
  }
};

// The AFT pool's per-tile partials (tile t's d channels at t * d): the largest key, the sum of
// e^(key - largest) and of e^(key - largest) * value over the tile's rows.
struct FastNetwork::Pools {
  Pools(int tile_count, int d)
      : tiles(tile_count),
        width(d),
        largest(static_cast<std::size_t>(tile_count) * d),
        sum(largest.size()),
        acc(largest.size()),
        weight(largest.size()),
        top(d),
        total(d) {}

  // pooled = sum of acc / sum of sum over the tiles, each rescaled to the largest key: combined
  // in tile order, so the same whatever the thread count. Channels innermost and one
  // exp_in_place: the other threads wait for this step.
  void combine(Isa isa, float* pooled) {
    const int d = width;
    std::fill(top.begin(), top.end(), -std::numeric_limits<float>::infinity());
    for (int t = 0; t < tiles; ++t)
      for (int c = 0; c < d; ++c) top[c] = std::max(top[c], largest[t * d + c]);
    for (int t = 0; t < tiles; ++t)
      for (int c = 0; c < d; ++c) weight[t * d + c] = largest[t * d + c] - top[c];
    exp_in_place(isa, weight.data(), weight.size());
    std::fill(total.begin(), total.end(), 0.0F);
    std::fill(pooled, pooled + d, 0.0F);
    for (int t = 0; t < tiles; ++t) {
      for (int c = 0; c < d; ++c) {
        total[c] += sum[t * d + c] * weight[t * d + c];
        pooled[c] += acc[t * d + c] * weight[t * d + c];
      }
    }
    for (int c = 0; c < d; ++c) pooled[c] /= total[c];
  }

  int tiles, width;
  std::vector<float> largest, sum, acc;
  std::vector<float> weight, top, total;  // combine()'s buffers
};

bool FastNetwork::supports(const ModelConfig& config) {
  return config.attention == Attention::kAFT;
}

FastNetwork::FastNetwork(const ModelConfig& config, const TensorMap& tensors, Precision precision,
                         Isa isa)
    : config_(config),
      precision_(precision),
      isa_(isa),
      fused_aft_(aft_fusable(isa, config.descriptor_dim)) {
  if (!supports(config)) throw Error("the fast engine runs attention-free (AFT) models only");
  if (!isa_supported(isa) || !precision_supported(isa, precision)) {
    throw Error(precision_name(precision) + " is not available on " + isa_name(isa) +
                " for this CPU");
  }
  // The geometry encoder's first layer reads raw positions, scales and angles (4 or so
  // inputs): it stays float32; its wider layers see ReLU activations and take the precision.
  keypoint_encoder_ = mlp_of(tensors, "kenc.encoder", config.keypoint_encoder.size() + 1,
                             Precision::kFloat32, precision);
  if (!config.descriptor_encoder.empty()) {
    descriptor_encoder_ =
        mlp_of(tensors, "denc.encoder", config.descriptor_encoder.size() + 1, precision, precision);
  }
  const auto norm = [&](const std::string& prefix) {
    return Norm{tensor(tensors, prefix + ".weight").data, tensor(tensors, prefix + ".bias").data};
  };
  input_norm_ = norm("layer_norm");
  for (int l = 0; l < config.attentional_layers; ++l) {
    const std::string p = "attn_proj.layers." + std::to_string(l);
    Layer t;
    t.query_key_value = fused_linear_of(
        tensors, {p + ".attn.query", p + ".attn.key", p + ".attn.value"}, precision, fused_aft_);
    t.proj = linear_of(tensors, p + ".attn.proj", precision);
    t.ffn_in = linear_of(tensors, p + ".ffn.mlp.0", precision);
    t.ffn_out = linear_of(tensors, p + ".ffn.mlp.2", precision);
    t.attn_norm = norm(p + ".attn.layer_norm");
    t.ffn_norm = norm(p + ".ffn.layer_norm");
    layers_.push_back(std::move(t));
  }
  // An int8 final projection's rounding lands directly in the output: in a float descriptor
  // (SIFT+Boost-F on boat: 0.7 MMA@3 points below float32, 0.2 with this layer in float32) and
  // in the bits whose pre-activation is near zero (ORB+Boost-B: 0.5-0.7 points, 0.1-0.5 with
  // it in float32). It is 2.5 % of ORB+Boost-B's multiply-adds.
  final_proj_ = linear_of(tensors, "final_proj",
                          precision == Precision::kInt8 ? Precision::kFloat32 : precision);
}

// out (rows x width of the last layer) = residual + mlp(in): ReLU between layers, none after
// the last. residual has out's stride and may be out.
void FastNetwork::mlp(const std::vector<PackedLinear>& layers, const float* in, int in_stride,
                      int rows, const float* residual, float* out, int out_stride,
                      Scratch& s) const {
  const float* x = in;
  int x_stride = in_stride;
  for (std::size_t i = 0; i < layers.size(); ++i) {
    const PackedLinear& l = layers[i];
    if (i + 1 == layers.size()) {
      linear(isa_, l, x, rows, x_stride, out, out_stride, Activation::kNone, residual, out_stride);
      return;
    }
    float* y = (i % 2 == 0) ? s.a.data() : s.b.data();
    linear(isa_, l, x, rows, x_stride, y, l.out, Activation::kReLU);
    x = y;
    x_stride = l.out;
  }
}

void FastNetwork::layer_norm(const Norm& norm, float* x, int rows) const {
  RowSteps::layer_norm(isa_, x, rows, config_.descriptor_dim, norm.gamma.data(), norm.beta.data(),
                       config_.layer_norm_eps);
}

// x = descriptors + descriptor_encoder(descriptors) + keypoint_encoder(geometry), normalised.
void FastNetwork::self_boost(const float* geometry, const float* descriptors, int rows, float* x,
                             Scratch& s) const {
  const int d = config_.descriptor_dim;
  if (descriptor_encoder_.empty()) {
    std::copy(descriptors, descriptors + static_cast<std::ptrdiff_t>(rows) * d, x);
  } else {
    mlp(descriptor_encoder_, descriptors, d, rows, descriptors, x, d, s);
  }
  mlp(keypoint_encoder_, geometry, config_.keypoint_dim, rows, x, x, d, s);
  if (!layers_.empty()) layer_norm(input_norm_, x, rows);
}

// A tile's gates sigmoid(query), and its share of the AFT pool: per channel the largest key,
// the sum of e^(key - largest) and of e^(key - largest) * value over the tile's rows.
void FastNetwork::keys_values(std::size_t layer, const float* x, int rows, float* gates,
                              float* pool_max, float* pool_sum, float* pool_acc, Scratch& s) const {
  const Layer& t = layers_[layer];
  const int d = config_.descriptor_dim;
  if (fused_aft_) {
    std::fill(pool_max, pool_max + d, -std::numeric_limits<float>::infinity());
    std::fill(pool_sum, pool_sum + d, 0.0F);
    std::fill(pool_acc, pool_acc + d, 0.0F);
    linear_aft(isa_, t.query_key_value, x, rows, d, d, {gates, pool_max, pool_sum, pool_acc});
    return;
  }
  float* qkv = s.qkv.data();
  linear(isa_, t.query_key_value, x, rows, d, qkv, 3 * d, Activation::kNone);
  RowSteps::sigmoid(isa_, qkv, 3 * d, rows, d, gates);
  const float* keys = qkv + d;
  RowSteps::pool(isa_, keys, keys + d, rows, d, 3 * d, pool_max, pool_sum, pool_acc);
}

// The rest of the layer: the gates times the pool, projection, residual, norm, feed-forward.
// `pooled` is null when `proj` has the pool folded into its weights (float32).
void FastNetwork::cross_boost(std::size_t layer, const PackedLinear& proj, const float* pooled,
                              const float* gates, int rows, float* x, Scratch& s) const {
  const Layer& t = layers_[layer];
  const int d = config_.descriptor_dim;
  const float* in = gates;
  if (pooled != nullptr) {
    float* gated = s.qkv.data();
    for (int r = 0; r < rows; ++r) {
      const std::ptrdiff_t row = static_cast<std::ptrdiff_t>(r) * d;
      for (int c = 0; c < d; ++c) gated[row + c] = gates[row + c] * pooled[c];
    }
    in = gated;
  }
  linear(isa_, proj, in, rows, d, x, d, Activation::kNone, x, d);
  layer_norm(t.attn_norm, x, rows);
  linear(isa_, t.ffn_in, x, rows, d, s.a.data(), t.ffn_in.out, Activation::kReLU);
  linear(isa_, t.ffn_out, s.a.data(), rows, t.ffn_in.out, x, d, Activation::kNone, x, d);
  layer_norm(t.ffn_norm, x, rows);
}

void FastNetwork::finish(const float* x, int rows, float* out) const {
  const int w = config_.network_output_dim();
  const auto n = static_cast<std::size_t>(rows) * w;
  linear(isa_, final_proj_, x, rows, config_.descriptor_dim, out, w, Activation::kNone);
  switch (config_.last_activation) {
    case featurebooster::Activation::kNone:
      break;
    case featurebooster::Activation::kReLU:
      for (std::size_t i = 0; i < n; ++i) out[i] = std::max(out[i], 0.0F);
      break;
    case featurebooster::Activation::kSigmoid:
      RowSteps::sigmoid(isa_, out, w, rows, w, out);
      break;
    case featurebooster::Activation::kTanh:
      RowSteps::tanh(isa_, out, n);
      break;
  }
  if (!config_.l2_normalization) return;
  RowSteps::l2_normalize(out, rows, w);
}

void FastNetwork::forward(const float* geometry, const float* descriptors, int n, float* out,
                          int threads) const {
  if (n <= 0) return;
  const int d = config_.descriptor_dim;
  const int tiles = (n + kTileRows - 1) / kTileRows;
  std::size_t hidden =
      static_cast<std::size_t>(std::max({widest(keypoint_encoder_), widest(descriptor_encoder_),
                                         2 * d, config_.network_output_dim()}));
  hidden *= kTileRows;
  const std::size_t dim = static_cast<std::size_t>(kTileRows) * d;
  // The image's activations, kept per calling thread between calls: fresh megabyte buffers
  // would be mapped and page-faulted on every boost.
  thread_local std::vector<float> caller_x, caller_gates;
  // Named references: a thread_local named inside the workers' lambdas would be theirs.
  std::vector<float>& x = caller_x;
  std::vector<float>& gates = caller_gates;
  const auto size = static_cast<std::size_t>(n) * d;
  if (x.size() < size) x.resize(size);
  if (!layers_.empty() && gates.size() < size) gates.resize(size);
  Pools pools(tiles, d);
  std::vector<float> pooled(d);
  const auto run = [&](const std::function<void(int, int, Scratch&)>& body) {
    featurebooster::detail::parallel_for(static_cast<std::size_t>(tiles), threads,
                                         [&](std::size_t tile) {
                                           thread_local Scratch s;
                                           s.reserve(hidden, dim);
                                           const int r0 = static_cast<int>(tile) * kTileRows;
                                           body(r0, std::min(kTileRows, n - r0), s);
                                         });
  };
  const auto rows_of = [&](std::vector<float>& m, int r0) {
    return m.data() + static_cast<std::ptrdiff_t>(r0) * d;
  };
  const auto keys_values_of = [&](std::size_t layer, int r0, int rows, Scratch& s) {
    const std::ptrdiff_t p = static_cast<std::ptrdiff_t>(r0 / kTileRows) * d;
    keys_values(layer, rows_of(x, r0), rows, rows_of(gates, r0), pools.largest.data() + p,
                pools.sum.data() + p, pools.acc.data() + p, s);
  };
  const auto finish_tile = [&](int r0, int rows) {
    finish(rows_of(x, r0), rows,
           out + static_cast<std::ptrdiff_t>(r0) * config_.network_output_dim());
  };
  run([&](int r0, int rows, Scratch& s) {
    self_boost(geometry + static_cast<std::ptrdiff_t>(r0) * config_.keypoint_dim,
               descriptors + static_cast<std::ptrdiff_t>(r0) * d, rows, rows_of(x, r0), s);
    if (layers_.empty()) {
      finish_tile(r0, rows);
    } else {
      keys_values_of(0, r0, rows, s);
    }
  });
  // proj(gates * pooled) = (proj diag(pooled))(gates): in float32 the pool goes into a copy of
  // the weights (d x d multiplies per layer) instead of into every row of the gates. Each thread
  // makes its own copy with its first tile of the layer (ORB+Boost-B's is 256 KB): one copy
  // made before the phase took 19 us per layer while the other threads waited, most of it
  // taking back the cache lines that they had read.
  static std::atomic<std::uint64_t> layers_run{0};
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    pools.combine(isa_, pooled.data());
    const PackedLinear& proj = layers_[l].proj;
    const bool folded = proj.precision == Precision::kFloat32;
    const std::uint64_t this_layer = ++layers_run;
    run([&](int r0, int rows, Scratch& s) {
      if (folded && s.pooled_proj_of != this_layer) {
        scale_inputs(proj, pooled.data(), s.pooled_proj);
        s.pooled_proj_of = this_layer;
      }
      cross_boost(l, folded ? s.pooled_proj : proj, folded ? nullptr : pooled.data(),
                  rows_of(gates, r0), rows, rows_of(x, r0), s);
      if (l + 1 < layers_.size()) {
        keys_values_of(l + 1, r0, rows, s);
      } else {
        finish_tile(r0, rows);
      }
    });
  }
}

}  // namespace featurebooster::fast
