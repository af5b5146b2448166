// Hostile or careless inputs to the weights and configuration loaders (docs/reliability.md):
// NaN, infinite and overflowing weights; folders, devices and random bytes given as weights;
// crafted files that would allocate far more memory than they hold; misspelt keys and
// out-of-range values in JSON configurations. Each is refused with a featurebooster::Error
// naming the bad input; none may crash, throw something else, or write garbage descriptors.
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "colmap_fixture.hpp"
#include "featurebooster/featurebooster.hpp"
#include "file_io.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

// ---------------------------------------------------------------------------------------------
// Helpers

using fbtest::contains;
using fbtest::error_of;

fb::ModelConfig small_config(const std::string& base, const std::string& name) {
  fb::ModelConfig c = fb::registry_model(base);
  c.name = name;
  c.attentional_layers = 1;
  c.check();
  return c;
}

// Random weights of `c`, changed by `edit`, written as safetensors with the configuration in
// the metadata (write_safetensors: save_model would not be the thing under test).
std::string write_model(const std::string& path, const fb::ModelConfig& c,
                        const std::function<void(fb::TensorMap&)>& edit) {
  fb::TensorMap tensors = fb::random_weights(c, 5);
  edit(tensors);
  fb::write_safetensors(path, tensors, {{"featurebooster_config", c.to_json().dump()}});
  return path;
}

// Every weight 3e38: finite, so it loads, but the first products overflow float32.
void overflow_everything(fb::TensorMap& tensors) {
  for (auto& [name, t] : tensors) std::fill(t.data.begin(), t.data.end(), 3e38F);
}

struct Inputs {
  fb::RowMatrixXf geometry;
  fb::RowMatrixXf descriptors;
};

Inputs inputs_for(const fb::ModelConfig& c, Eigen::Index n) {
  fb::RowMatrixXf d = fbtest::uniform_matrix(n, c.descriptor_dim, 3).cwiseAbs();
  fb::l2_normalize_rows(d);
  return {fbtest::uniform_matrix(n, c.keypoint_dim, 2), d};
}

fbtest::CommandResult colmap_boost(const std::string& args) {
  return fbtest::run_command(fbtest::colmap_boost_path() + " " + args);
}

// A state_dict pickle of `count` tensors t0, t1, ..., each a whole view of `numel` floats:
// of storage "0" for all when `one_storage`, else of storages "0", "1", ...
std::string state_dict_pickle(int count, std::int64_t numel, bool one_storage) {
  std::vector<fbtest::PickleView> views;
  for (int i = 0; i < count; ++i) {
    views.push_back(
        {"t" + std::to_string(i), one_storage ? "0" : std::to_string(i), numel, 0, {numel}, {1}});
  }
  return fbtest::pickle_views(views);
}

std::string zeros(std::size_t floats) { return std::string(floats * 4, '\0'); }

// ---------------------------------------------------------------------------------------------
// 1. NaN, infinite and overflowing weights

TEST(HostileWeights, NanWeightIsRefusedAtLoadNamingTheTensorAndTheFile) {
  const fb::ModelConfig c = small_config("SIFT+Boost-F", "nan-F");
  const std::string path =
      write_model(fbtest::temp_dir("hostile_nan") + "/nan.safetensors", c, [](fb::TensorMap& t) {
        t.at("final_proj.weight").data[7] = std::numeric_limits<float>::quiet_NaN();
      });
  for (const std::string& m :
       {error_of([&] { fb::load_model(path); }), error_of([&] { fb::Booster::load(path); })}) {
    EXPECT_TRUE(contains(m, path));
    EXPECT_TRUE(contains(m, "tensor 'final_proj.weight'"));
    EXPECT_TRUE(contains(m, "NaN"));
    EXPECT_TRUE(contains(m, "element 7"));
  }
}

TEST(HostileWeights, InfiniteWeightInATorchCheckpointIsRefusedAtLoad) {
  const fb::ModelConfig c = small_config("SIFT+Boost-F", "inf-F");
  const std::string dir = fbtest::temp_dir("hostile_inf");
  fb::TensorMap tensors = fb::random_weights(c, 6);
  tensors.at("kenc.encoder.0.bias").data[0] = -std::numeric_limits<float>::infinity();
  const std::string pth = dir + "/weights.pth";
  fbtest::write_bytes(pth, fbtest::make_torch_checkpoint(tensors));
  const std::string json = dir + "/inf-F.json";
  fbtest::write_bytes(json, c.to_json().dump());
  const std::string m = error_of([&] { fb::load_model(pth, json); });
  EXPECT_TRUE(contains(m, pth));
  EXPECT_TRUE(contains(m, "tensor 'kenc.encoder.0.bias'"));
  EXPECT_TRUE(contains(m, "infinite"));
  // A user JSON naming those weights is refused the same way.
  nlohmann::json with_weights = c.to_json();
  with_weights["weights"] = "weights.pth";
  fbtest::write_bytes(dir + "/mine.json", with_weights.dump());
  EXPECT_TRUE(contains(error_of([&] { fb::Booster::load(dir + "/mine.json"); }),
                       "tensor 'kenc.encoder.0.bias'"));
}

TEST(HostileWeights, OverflowingWeightsFailTheBoostNamingTheModel) {
  // 3e38 is finite, so the loader cannot tell; the network's output tells.
  const std::string dir = fbtest::temp_dir("hostile_overflow");
  const fb::ModelConfig fc = small_config("SIFT+Boost-F", "overflow-F");
  const std::string f_path = write_model(dir + "/f.safetensors", fc, overflow_everything);
  const Inputs in = inputs_for(fc, 16);
  for (const fb::Backend backend : {fb::Backend::kFast, fb::Backend::kReference}) {
    SCOPED_TRACE(fb::backend_name(backend));
    const fb::Booster booster = fb::Booster::load(f_path, "", {backend, 1, false});
    const std::string m = error_of([&] { booster.boost(in.geometry, in.descriptors); });
    EXPECT_TRUE(contains(m, "model 'overflow-F'"));
    EXPECT_TRUE(contains(m, "NaN or infinite"));
    std::vector<float> out(16 * static_cast<std::size_t>(fc.output_dim), 1.0F);
    EXPECT_TRUE(contains(
        error_of([&] { booster.boost(in.geometry.data(), in.descriptors.data(), 16, out.data()); }),
        "model 'overflow-F'"));
  }
  // Binary models: the float output is checked before its signs are taken as bits, on every
  // engine (the SIMD exp keeps a NaN a NaN, so tanh cannot turn it into +-1).
  const fb::ModelConfig bc = small_config("SIFT+Boost-B", "overflow-B");
  const std::string b_path = write_model(dir + "/b.safetensors", bc, overflow_everything);
  for (const fb::Backend backend : {fb::Backend::kFast, fb::Backend::kReference}) {
    SCOPED_TRACE(fb::backend_name(backend));
    const fb::Booster b = fb::Booster::load(b_path, "", {backend, 1, false});
    EXPECT_TRUE(contains(error_of([&] { b.boost_binary(in.geometry, in.descriptors); }),
                         "model 'overflow-B'"));
  }
  const fb::Booster binary = fb::Booster::load(b_path, "", {fb::Backend::kReference});
  std::vector<cv::KeyPoint> keypoints;
  for (int i = 0; i < 16; ++i) {
    const auto f = static_cast<float>(i);
    keypoints.emplace_back(10.0F + f, 20.0F + f, 4.0F, 30.0F * f);
  }
  cv::Mat descriptors(16, 128, CV_8U, cv::Scalar(7));
  EXPECT_TRUE(contains(error_of([&] { binary.boost(keypoints, descriptors, cv::Size(64, 64)); }),
                       "model 'overflow-B'"));
  // The same weights at sane values boost fine: the check refuses only what is not finite.
  const fb::Booster sane =
      fb::Booster::load(write_model(dir + "/ok.safetensors", bc, [](fb::TensorMap&) {}), "",
                        {fb::Backend::kReference});
  EXPECT_EQ(sane.boost_binary(in.geometry, in.descriptors).rows(), 16);
}

TEST(HostileWeights, BenchRefusesNanAndOverflowingWeights) {
  const std::string dir = fbtest::temp_dir("hostile_bench");
  const fb::ModelConfig c = small_config("SIFT+Boost-F", "overflow-F");
  const std::string nan = write_model(dir + "/nan.safetensors", c, [](fb::TensorMap& t) {
    t.at("layer_norm.weight").data[3] = std::numeric_limits<float>::quiet_NaN();
  });
  const std::string huge = write_model(dir + "/huge.safetensors", c, overflow_everything);
  const std::string args = " --num_keypoints 50 --repeats 1 --backend fast";
  const auto r_nan = colmap_boost("bench --model " + nan + args);
  EXPECT_NE(r_nan.status, 0) << r_nan.output;
  EXPECT_TRUE(contains(r_nan.output, "tensor 'layer_norm.weight' holds NaN"));
  const auto r_huge = colmap_boost("bench --model " + huge + args);
  EXPECT_NE(r_huge.status, 0) << r_huge.output;
  EXPECT_TRUE(contains(r_huge.output, "model 'overflow-F' produced NaN or infinite"));
}

bool same_blobs(const std::map<fb::image_t, fb::DescriptorBlob>& a,
                const std::map<fb::image_t, fb::DescriptorBlob>& b) {
  if (a.size() != b.size()) return false;
  for (const auto& [id, blob] : a) {
    const auto it = b.find(id);
    if (it == b.end() || it->second.rows != blob.rows || it->second.cols != blob.cols ||
        it->second.data != blob.data) {
      return false;
    }
  }
  return true;
}

TEST(HostileWeights, BoostCommandWritesNoDescriptorsFromBadWeights) {
  FB_REQUIRE_COLMAP();
  const std::string dir = fbtest::temp_dir("hostile_boost_command");
  const std::string db = fbtest::fresh_sift_database(dir + "/database.db");
  const auto before = fbtest::all_descriptors(db);
  ASSERT_FALSE(before.empty());
  fb::ModelConfig f = fb::registry_model("SIFT+Boost-F");
  f.attentional_layers = 1;
  fb::ModelConfig b = fb::registry_model("SIFT+Boost-B");
  b.attentional_layers = 1;
  const std::string boost = "boost --num_threads 1 --database_path " + db + " --model ";
  const std::string nan = write_model(dir + "/nan.safetensors", b, [](fb::TensorMap& t) {
    t.at("final_proj.bias").data[0] = std::numeric_limits<float>::quiet_NaN();
  });
  const auto r_nan = colmap_boost(boost + nan);
  EXPECT_NE(r_nan.status, 0) << r_nan.output;
  EXPECT_TRUE(contains(r_nan.output, "tensor 'final_proj.bias' holds NaN"));
  // Overflowing weights, float output on the default (fast) engine...
  const auto r_float =
      colmap_boost(boost + write_model(dir + "/f.safetensors", f, overflow_everything));
  EXPECT_NE(r_float.status, 0) << r_float.output;
  EXPECT_TRUE(contains(r_float.output, "model 'SIFT+Boost-F' produced NaN or infinite"));
  // ... and binary output, checked before the signs become bits.
  const auto r_binary =
      colmap_boost(boost + write_model(dir + "/b.safetensors", b, overflow_everything));
  EXPECT_NE(r_binary.status, 0) << r_binary.output;
  EXPECT_TRUE(contains(r_binary.output, "model 'SIFT+Boost-B' produced NaN or infinite"));
  EXPECT_TRUE(same_blobs(fbtest::all_descriptors(db), before))
      << "a failed boost changed the database's descriptors";
}

// ---------------------------------------------------------------------------------------------
// 2. Folders, devices and random bytes as weights; files that would allocate far beyond
// their size

TEST(HostileInputFiles, FolderGivenAsWeightsOrConfigurationIsNamed) {
  const std::string dir = fbtest::temp_dir("hostile_folder");
  const std::string named = dir + "/looks.safetensors";
  fs::create_directories(named);
  fs::create_directories(dir + "/looks.pth");
  // The readers themselves (a folder seeks to a "size" of 2^63 - 1: std::bad_alloc).
  EXPECT_TRUE(contains(error_of([&] { fb::detail::read_file_bytes(dir); }),
                       "'" + dir + "' is a folder, not a file"));
  EXPECT_TRUE(contains(error_of([&] { fb::read_safetensors(named); }), "is a folder, not a file"));
  EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(dir + "/looks.pth"); }),
                       "is a folder, not a file"));
  // The model and configuration entry points.
  for (const std::string& model : {dir, named, dir + "/looks.pth"}) {
    SCOPED_TRACE(model);
    EXPECT_TRUE(contains(error_of([&] { fb::load_model(model); }),
                         "model '" + model + "' is a folder, not a file"));
  }
  EXPECT_TRUE(contains(error_of([&] { fb::resolve_config(dir); }),
                       "configuration '" + dir + "' is a folder, not a file"));
  // A JSON configuration whose "weights" is a folder.
  nlohmann::json j = {{"base", "SIFT+Boost-F"}, {"weights", "looks.safetensors"}};
  fbtest::write_bytes(dir + "/mine.json", j.dump());
  EXPECT_TRUE(contains(error_of([&] { fb::Booster::load(dir + "/mine.json"); }),
                       "'" + named + "' is a folder, not a file"));
  // The same through the real tool: a message naming the folder, not std::bad_alloc.
  for (const std::string& model : {dir, dir + "/mine.json"}) {
    const auto r = colmap_boost("bench --num_keypoints 10 --repeats 1 --model " + model);
    EXPECT_EQ(r.status, 1) << r.output;
    EXPECT_TRUE(contains(r.output, "is a folder, not a file"));
    EXPECT_FALSE(contains(r.output, "bad_alloc"));
  }
}

TEST(HostileInputFiles, DeviceGivenAsWeightsIsNotAFile) {
  if (!fs::exists("/dev/null")) GTEST_SKIP() << "no /dev/null here";
  EXPECT_TRUE(contains(error_of([] { fb::read_safetensors("/dev/null"); }),
                       "'/dev/null' is not a regular file"));
  EXPECT_TRUE(contains(error_of([] { fb::load_model("/dev/null"); }), "is not a regular file"));
}

TEST(HostileInputFiles, RandomBytesAreRefusedByEveryLoader) {
  const std::string dir = fbtest::temp_dir("hostile_random");
  std::mt19937 rng(77);
  std::string noise(1 << 16, '\0');
  for (char& ch : noise) ch = static_cast<char>(rng());
  const std::vector<std::pair<std::string, std::string>> cases = {
      {".bin", "expected a .safetensors, .pth or .json model file"},
      {".safetensors", "truncated or corrupt"},
      {".pth", "not a zip archive"},
      {".json", "is not valid JSON"}};
  for (const auto& [ext, message] : cases) {
    const std::string path = dir + "/x" + ext;
    fbtest::write_bytes(path, noise);
    SCOPED_TRACE(path);
    EXPECT_TRUE(contains(error_of([&] { fb::load_model(path, ""); }), message));
    const auto r = colmap_boost("bench --num_keypoints 10 --repeats 1 --model " + path);
    EXPECT_EQ(r.status, 1) << r.output;
    EXPECT_TRUE(contains(r.output, message));
  }
}

TEST(HostileInputFiles, SafetensorsWhoseTensorsShareBytesAreRefused) {
  // 200 tensors all claiming the same 1 MiB: 200 MiB of memory from a 1 MiB file.
  constexpr std::size_t kFloats = 1 << 18;
  nlohmann::json header = nlohmann::json::object();
  for (int i = 0; i < 200; ++i) {
    header["t" + std::to_string(i)] = {
        {"dtype", "F32"}, {"shape", {kFloats}}, {"data_offsets", {0, kFloats * 4}}};
  }
  const std::string text = header.dump();
  const std::string file = fbtest::safetensors_bytes(text, zeros(kFloats));
  const std::string path = fbtest::temp_dir("hostile_st_overlap") + "/shared.safetensors";
  fbtest::write_bytes(path, file);
  const std::string m = error_of([&] { fb::read_safetensors(path); });
  EXPECT_TRUE(contains(m, path));
  EXPECT_TRUE(contains(m, "share data bytes"));
}

TEST(HostileInputFiles, ZipEntriesSharingBytesAreRefused) {
  // One deflated MiB of zeros named by 200 entries: a 40 KiB file inflating to 200 MiB.
  constexpr std::int64_t kFloats = 1 << 18;
  std::vector<fbtest::ZipEntry> entries;
  const std::string pickle = state_dict_pickle(200, kFloats, false);
  entries.push_back({"archive/data.pkl", pickle, false, -1});
  entries.push_back({"archive/data/0", zeros(kFloats), true, -1});
  for (int i = 1; i < 200; ++i)
    entries.push_back({"archive/data/" + std::to_string(i), "", true, 1});
  const std::string zip = fbtest::make_zip(entries);
  ASSERT_LT(zip.size(), std::size_t{64} << 10);
  const std::string path = fbtest::temp_dir("hostile_zip_overlap") + "/bomb.pth";
  fbtest::write_bytes(path, zip);
  const std::string m = error_of([&] { fb::read_torch_checkpoint(path); });
  EXPECT_TRUE(contains(m, path));
  EXPECT_TRUE(contains(m, "overlap"));
}

TEST(HostileInputFiles, PickleThatBuildsMillionsOfValuesIsRefused) {
  // 4 M lists appended to one list: 8 MiB of pickle, deflated to a small file, would build
  // about a gigabyte of values.
  std::string pickle = "\x80\x02]";
  std::mt19937 rng(5);
  pickle.reserve(std::size_t{9} << 20);
  for (int i = 0; i < (1 << 22); ++i) {
    // An occasional small integer keeps the stream within deflate's 1:1032 ratio.
    if (i % 64 == 0) {
      pickle += 'K';
      pickle += static_cast<char>(rng());
      pickle += 'a';
    }
    pickle += "]a";
  }
  pickle += '.';
  const std::string zip = fbtest::make_zip({{"archive/data.pkl", pickle, true, -1}});
  ASSERT_LT(zip.size(), std::size_t{1} << 20);
  const std::string path = fbtest::temp_dir("hostile_pickle_bomb") + "/bomb.pth";
  fbtest::write_bytes(path, zip);
  const std::string m = error_of([&] { fb::read_torch_checkpoint(path); });
  EXPECT_TRUE(contains(m, path));
  EXPECT_TRUE(contains(m, "MiB of values"));
}

TEST(HostileInputFiles, ManyViewsOfOneStorageAreRefused) {
  // 100 tensors each viewing one whole 4 MiB storage: 400 MiB from a 4 MiB file.
  constexpr std::int64_t kFloats = 1 << 20;
  const std::string zip =
      fbtest::make_zip({{"archive/data.pkl", state_dict_pickle(100, kFloats, true), false, -1},
                        {"archive/data/0", zeros(kFloats), true, -1}});
  const std::string path = fbtest::temp_dir("hostile_views") + "/views.pth";
  fbtest::write_bytes(path, zip);
  const std::string m = error_of([&] { fb::read_torch_checkpoint(path); });
  EXPECT_TRUE(contains(m, path));
  EXPECT_TRUE(contains(m, "more than the " + std::to_string(kFloats) + " the checkpoint stores"));
  // A few views of one storage (tied weights, slices) still load.
  const std::string few_path = fbtest::temp_dir("hostile_views_few") + "/few.pth";
  fbtest::write_bytes(
      few_path, fbtest::make_zip({{"archive/data.pkl", state_dict_pickle(2, 1000, true), false, -1},
                                  {"archive/data/0", zeros(1000), false, -1}}));
  EXPECT_EQ(fb::read_torch_checkpoint(few_path).size(), 2U);
}

// ---------------------------------------------------------------------------------------------
// 3. JSON configurations: unknown keys, values out of range, wrong types

std::string config_error(const std::string& text) {
  return error_of([&] { fb::ModelConfig::from_json(nlohmann::json::parse(text)); });
}

TEST(StrictConfig, UnknownKeysAreRefusedNamingTheKeyAndTheKnownOnes) {
  const std::string typo = config_error(R"({"base": "SIFT+Boost-F", "last_activaton": "tanh"})");
  EXPECT_TRUE(contains(typo, "unknown key 'last_activaton'"));
  EXPECT_TRUE(contains(typo, "did you mean 'last_activation'?"));
  EXPECT_TRUE(contains(typo, "known keys: name, feature, keypoint_dim"));
  EXPECT_TRUE(contains(typo, "base, weights"));
  const std::string stranger = config_error(R"({"base": "SIFT+Boost-F", "colour": "blue"})");
  EXPECT_TRUE(contains(stranger, "unknown key 'colour'"));
  EXPECT_FALSE(contains(stranger, "did you mean"));
  const std::string match =
      config_error(R"({"base": "SIFT+Boost-F", "match": {"max_ratoi": 0.7}})");
  EXPECT_TRUE(contains(match, "'match'"));
  EXPECT_TRUE(contains(match, "unknown key 'max_ratoi' (did you mean 'max_ratio'?)"));
  // A file names itself; so does a model's metadata.
  const std::string dir = fbtest::temp_dir("strict_config_unknown");
  fbtest::write_bytes(dir + "/typo.json", R"({"base": "SIFT+Boost-F", "atention": "aft"})");
  const std::string file = error_of([&] { fb::resolve_config(dir + "/typo.json"); });
  EXPECT_TRUE(contains(file, "configuration file '" + dir + "/typo.json'"));
  EXPECT_TRUE(contains(file, "unknown key 'atention' (did you mean 'attention'?)"));
  const fb::ModelConfig c = small_config("SIFT+Boost-F", "meta");
  nlohmann::json meta = c.to_json();
  meta["num_head"] = 4;
  const fb::TensorMap tensors = fb::random_weights(c, 1);
  fb::write_safetensors(dir + "/meta.safetensors", tensors,
                        {{"featurebooster_config", meta.dump()}});
  const std::string in_metadata = error_of([&] { fb::load_model(dir + "/meta.safetensors"); });
  EXPECT_TRUE(contains(in_metadata, dir + "/meta.safetensors: metadata 'featurebooster_config'"));
  EXPECT_TRUE(contains(in_metadata, "unknown key 'num_head'"));
  // And the real tool says so.
  const auto r = colmap_boost("models --model " + dir + "/typo.json");
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "unknown key 'atention'"));
}

TEST(StrictConfig, EveryKeyTheProjectWritesStillLoads) {
  // Registry entries, to_json() output (the safetensors metadata) and user JSON keys.
  for (const std::string& name : fb::registry_model_names()) {
    SCOPED_TRACE(name);
    nlohmann::json j = fb::registry_model(name).to_json();
    EXPECT_EQ(fb::ModelConfig::from_json(j).to_json(), j);
    j["base"] = name;
    j["weights"] = "elsewhere.safetensors";
    EXPECT_EQ(fb::ModelConfig::from_json(j).to_json(), fb::registry_model(name).to_json());
  }
  // The installed models (their metadata was written by an earlier to_json()).
  for (const char* name : {"SIFT+Boost-F", "SIFT+Boost-B", "ORB+Boost-B"}) {
    SCOPED_TRACE(name);
    EXPECT_EQ(fb::load_model(name).config.name, name);
  }
  // The README's user configuration.
  const std::string dir = fbtest::temp_dir("strict_config_keys");
  const fb::ModelConfig mine = small_config("SIFT+Boost-F", "my-sift");
  fb::save_model(dir + "/my-sift.safetensors", mine, fb::random_weights(mine, 2));
  fbtest::write_bytes(dir + "/my-sift.json", R"({"base": "SIFT+Boost-F", "name": "my-sift",
      "attentional_layers": 1, "weights": "my-sift.safetensors"})");
  EXPECT_EQ(fb::Booster::load(dir + "/my-sift.json").config().name, "my-sift");
}

struct BadValue {
  const char* json;  // keys added to {"base": "SIFT+Boost-F"}
  std::vector<const char*> expected;
};

void expect_refused(const std::vector<BadValue>& cases) {
  for (const BadValue& c : cases) {
    SCOPED_TRACE(c.json);
    const std::string m = config_error(R"({"base": "SIFT+Boost-F", )" + std::string(c.json) + "}");
    for (const char* part : c.expected) EXPECT_TRUE(contains(m, part));
  }
}

TEST(StrictConfig, IntegersMustFitAndBeInRange) {
  expect_refused({
      // 99999999999 used to be truncated to an int silently; 4294967300 wrapped to 4.
      {R"("attentional_layers": 99999999999)",
       {"'attentional_layers'", "99999999999", "does not fit a 32-bit integer"}},
      {R"("attentional_layers": 4294967300)", {"'attentional_layers'", "does not fit"}},
      {R"("num_heads": -4294967292)", {"'num_heads'", "does not fit"}},
      {R"("keypoint_encoder": [32, 99999999999])", {"'keypoint_encoder'", "does not fit"}},
      {R"("attentional_layers": 65)", {"attentional_layers must be between 0 and 64, got 65"}},
      {R"("attentional_layers": -1)", {"attentional_layers must be between 0 and 64, got -1"}},
      {R"("descriptor_dim": 100000)", {"descriptor_dim must be between 1 and 65536"}},
      {R"("output_dim": 0)", {"output_dim must be between 1 and 65536, got 0"}},
      {R"("output_dim": 1000000)", {"output_dim must be between 1 and 65536"}},
      {R"("keypoint_encoder": [32, 70000, 128])", {"keypoint_encoder must be between 1 and 65536"}},
      {R"("descriptor_encoder": [256, -5])", {"descriptor_encoder must be between 1 and 65536"}},
  });
  std::string many = "[";
  for (int i = 0; i < 65; ++i) many += std::string(i == 0 ? "" : ", ") + "128";
  many += "]";
  const std::string layers =
      config_error(R"({"base": "SIFT+Boost-F", "descriptor_encoder": )" + many + "}");
  EXPECT_TRUE(contains(layers, "descriptor_encoder has 65 layers (at most 64)"));
  expect_refused({
      {R"("num_heads": 0)", {"num_heads must be between 1 and 128, got 0"}},
      {R"("attention": "multihead", "num_heads": 256)", {"num_heads must be between 1 and 128"}},
      {R"("attentional_layers": 4.0)", {"'attentional_layers' must be an integer"}},
  });
}

TEST(StrictConfig, FloatsMustBeFiniteAndInRange) {
  expect_refused({
      {R"("layer_norm_eps": 0)", {"layer_norm_eps must be a finite positive number"}},
      {R"("layer_norm_eps": -1e-6)", {"layer_norm_eps must be a finite positive number"}},
      // Beyond a float: infinity once converted.
      {R"("layer_norm_eps": 1e39)", {"'layer_norm_eps'", "is not a finite number"}},
      // Below a float's smallest: zero once converted.
      {R"("layer_norm_eps": 1e-50)", {"layer_norm_eps must be a finite positive number"}},
      {R"("opencv_size_divisor": 0)", {"opencv_size_divisor must be a finite positive number"}},
      {R"("opencv_size_divisor": -2)", {"opencv_size_divisor must be a finite positive number"}},
      {R"("match": {"max_ratio": 0})", {"match.max_ratio must be in (0, 1]"}},
      {R"("match": {"max_ratio": 1.5})", {"match.max_ratio must be in (0, 1]"}},
      {R"("match": {"max_ratio": -0.8})", {"match.max_ratio must be in (0, 1]"}},
      {R"("match": {"max_distance": -1})", {"match.max_distance must be a finite number >= 0"}},
      {R"("match": {"max_distance": 1e300})", {"'match.max_distance'", "not a finite number"}},
      {R"("append_input_weight": -0.5, "output_dim": 256)",
       {"append_input_weight must be a finite number >= 0"}},
      {R"("append_input_weight": 1e39, "output_dim": 256)",
       {"'append_input_weight'", "is not a finite number"}},
  });
  // The edges are accepted: a ratio of 1 (no ratio test) and a distance of 0.
  const fb::ModelConfig edge = fb::ModelConfig::from_json(nlohmann::json::parse(
      R"({"base": "SIFT+Boost-F", "match": {"max_ratio": 1, "max_distance": 0}})"));
  EXPECT_EQ(edge.match.max_ratio, 1.0);
  EXPECT_EQ(edge.match.max_distance, 0.0);
}

TEST(StrictConfig, WrongTypesAreErrorsNamingTheKey) {
  expect_refused({
      {R"("attention": 3)", {"'attention' must be a string"}},
      {R"("last_activation": null)", {"'last_activation' must be a string"}},
      {R"("name": 5)", {"'name' must be a string"}},
      {R"("l2_normalization": "yes")", {"'l2_normalization' must be true or false"}},
      {R"("binary": 1)", {"'binary' must be true or false"}},
      {R"("reduced_precision": "bf16")", {"'reduced_precision' must be a list of strings"}},
      {R"("match": 0.8)", {"'match' must be an object"}},
      {R"("match": {"max_ratio": "0.8"})", {"'match.max_ratio' must be a number"}},
      {R"("layer_norm_eps": "small")", {"'layer_norm_eps' must be a number"}},
  });
  EXPECT_TRUE(contains(config_error(R"({"base": 5})"), "'base' must be a string"));
  // "weights" must name a file.
  const std::string dir = fbtest::temp_dir("strict_config_types");
  fbtest::write_bytes(dir + "/w.json", R"({"base": "SIFT+Boost-F", "weights": 5})");
  EXPECT_TRUE(contains(error_of([&] { fb::load_model(dir + "/w.json"); }),
                       "\"weights\" must be a file name"));
}

}  // namespace
