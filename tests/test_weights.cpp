// Weights IO: safetensors and torch.save checkpoints, the restricted pickle reader, corrupt
// and truncated files, and the shape and key checks of save_model and Booster::load.
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "featurebooster/featurebooster.hpp"
#include "test_support.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

// ---------------------------------------------------------------------------------------------
// Helpers

using fbtest::contains;
using fbtest::error_of;
using fbtest::pickle_unicode;
using fbtest::pickle_views;
using View = fbtest::PickleView;

::testing::AssertionResult identical(const fb::TensorMap& got, const fb::TensorMap& want) {
  if (got.size() != want.size()) {
    return ::testing::AssertionFailure()
           << "got " << got.size() << " tensors, want " << want.size();
  }
  for (const auto& [name, w] : want) {
    const auto it = got.find(name);
    if (it == got.end()) return ::testing::AssertionFailure() << "tensor '" << name << "' missing";
    const fb::Tensor& g = it->second;
    if (g.shape != w.shape)
      return ::testing::AssertionFailure() << "'" << name << "' shape differs";
    if (g.data.size() != w.data.size()) {
      return ::testing::AssertionFailure() << "'" << name << "' size differs";
    }
    if (!w.data.empty() && std::memcmp(g.data.data(), w.data.data(), w.data.size() * 4) != 0) {
      return ::testing::AssertionFailure() << "'" << name << "' data differs";
    }
  }
  return ::testing::AssertionSuccess();
}

::testing::AssertionResult bitwise_equal(const fb::RowMatrixXf& a, const fb::RowMatrixXf& b) {
  if (a.rows() != b.rows() || a.cols() != b.cols()) {
    return ::testing::AssertionFailure() << "sizes differ: " << a.rows() << "x" << a.cols()
                                         << " vs " << b.rows() << "x" << b.cols();
  }
  if (a.size() > 0 &&
      std::memcmp(a.data(), b.data(), static_cast<std::size_t>(a.size()) * sizeof(float)) != 0) {
    return ::testing::AssertionFailure()
           << "values differ (max |diff| " << (a - b).cwiseAbs().maxCoeff() << ")";
  }
  return ::testing::AssertionSuccess();
}

struct Inputs {
  fb::RowMatrixXf geometry;
  fb::RowMatrixXf descriptors;
};

Inputs random_inputs(const fb::ModelConfig& config, int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> coord(-1.0F, 1.0F);
  std::uniform_real_distribution<float> value(0.0F, 1.0F);
  Inputs in{fb::RowMatrixXf(n, config.keypoint_dim), fb::RowMatrixXf(n, config.descriptor_dim)};
  for (Eigen::Index i = 0; i < in.geometry.size(); ++i) in.geometry.data()[i] = coord(rng);
  for (Eigen::Index i = 0; i < in.descriptors.size(); ++i) in.descriptors.data()[i] = value(rng);
  in.descriptors.rowwise().normalize();
  return in;
}

std::string float_bytes(const std::vector<float>& v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float));
}

// A checkpoint whose pickle is `pickle` and whose storages are `storages` (key -> floats).
std::string checkpoint_with(
    const std::string& pickle,
    const std::vector<std::pair<std::string, std::vector<float>>>& storages) {
  std::vector<std::pair<std::string, std::string>> entries{{"archive/data.pkl", pickle}};
  for (const auto& [key, values] : storages) {
    entries.emplace_back("archive/data/" + key, float_bytes(values));
  }
  entries.emplace_back("archive/version", "3\n");
  return fbtest::make_zip(entries);
}

// A checkpoint of `tensors` whose pickle is replaced by `pickle`.
std::string write_checkpoint(const std::string& dir, const std::string& file,
                             const std::string& pickle) {
  fb::TensorMap tensors;
  tensors["w"] = fb::Tensor{{2}, {1.0F, 2.0F}};
  const std::string path = dir + "/" + file;
  fbtest::write_bytes(path, fbtest::make_torch_checkpoint(tensors, pickle));
  return path;
}

std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  for (std::size_t pos = s.find(from); pos != std::string::npos;
       pos = s.find(from, pos + to.size())) {
    s.replace(pos, from.size(), to);
  }
  return s;
}

using fbtest::safetensors_bytes;

fb::ModelConfig small_config() {
  fb::ModelConfig c = fb::registry_model("SIFT+Boost-F");
  c.attentional_layers = 1;
  c.check();
  return c;
}

// ---------------------------------------------------------------------------------------------
// 1. safetensors round trip

TEST(Safetensors, SaveModelRoundTripIsBitExact) {
  const fb::ModelConfig config = fb::registry_model("SIFT+Boost-F");
  const fb::TensorMap tensors = fb::random_weights(config, 7);
  const std::string dir = fbtest::temp_dir("weights_roundtrip");
  const std::string path = dir + "/model.safetensors";
  fb::save_model(path, config, tensors);

  // The write is atomic: nothing but the finished file is left behind.
  std::vector<std::string> files;
  for (const auto& entry : fs::directory_iterator(dir)) files.push_back(entry.path().string());
  EXPECT_EQ(files, std::vector<std::string>{path});

  const fb::SafetensorsFile file = fb::read_safetensors(path);
  EXPECT_TRUE(identical(file.tensors, tensors));
  ASSERT_EQ(file.metadata.count("featurebooster_config"), 1U);
  const fb::ModelConfig parsed =
      fb::ModelConfig::from_json(nlohmann::json::parse(file.metadata.at("featurebooster_config")));
  EXPECT_EQ(parsed.to_json(), config.to_json());

  const fb::Booster loaded = fb::Booster::load(path);
  const fb::Booster direct = fb::Booster::from_tensors(config, tensors);
  EXPECT_EQ(loaded.config().to_json(), config.to_json());
  const Inputs in = random_inputs(config, 57, 11);
  const fb::RowMatrixXf a = loaded.boost(in.geometry, in.descriptors);
  const fb::RowMatrixXf b = direct.boost(in.geometry, in.descriptors);
  EXPECT_EQ(a.rows(), 57);
  EXPECT_EQ(a.cols(), config.output_dim);
  EXPECT_TRUE(bitwise_equal(a, b));
  EXPECT_TRUE(a.allFinite());
}

TEST(Safetensors, DifferentSeedsGiveDifferentWeights) {
  const fb::ModelConfig config = small_config();
  EXPECT_FALSE(identical(fb::random_weights(config, 1), fb::random_weights(config, 2)));
  EXPECT_TRUE(identical(fb::random_weights(config, 3), fb::random_weights(config, 3)));
}

// ---------------------------------------------------------------------------------------------
// 2. safetensors layout, parsed by hand

TEST(Safetensors, WrittenLayoutFollowsTheFormat) {
  fb::TensorMap tensors;
  tensors["b.second"] = fb::Tensor{{2, 3}, {1.0F, -2.0F, 3.5F, 4.0F, 5.25F, -6.0F}};
  tensors["a.first"] = fb::Tensor{{3}, {0.5F, 1e-30F, -7.0F}};
  tensors["c.scalar_like"] = fb::Tensor{{1, 1, 1}, {42.0F}};
  tensors["d.empty"] = fb::Tensor{{0, 4}, {}};
  const std::string dir = fbtest::temp_dir("weights_layout");
  // Metadata values of every length mod 8 exercise every amount of padding.
  for (std::size_t pad = 0; pad < 8; ++pad) {
    SCOPED_TRACE("metadata length " + std::to_string(pad));
    const std::string path = dir + "/layout.safetensors";
    const std::map<std::string, std::string> metadata{{"note", std::string(pad, 'x')}};
    fb::write_safetensors(path, tensors, metadata);
    const std::string bytes = fbtest::read_bytes(path);
    ASSERT_GE(bytes.size(), 8U);
    std::uint64_t header_len = 0;
    for (int i = 7; i >= 0; --i) {
      header_len =
          (header_len << 8) | static_cast<unsigned char>(bytes[static_cast<std::size_t>(i)]);
    }
    EXPECT_EQ(header_len % 8, 0U);
    ASSERT_LE(8 + header_len, bytes.size());
    const std::string header_text = bytes.substr(8, header_len);
    // Padding, if any, is trailing spaces after the JSON object.
    const std::size_t end = header_text.find_last_not_of(' ');
    ASSERT_NE(end, std::string::npos);
    EXPECT_EQ(header_text[end], '}');
    EXPECT_LT(header_text.size() - end - 1, 8U);
    const nlohmann::json header = nlohmann::json::parse(header_text);
    ASSERT_TRUE(header.is_object());
    EXPECT_EQ(header.at("__metadata__"), nlohmann::json(metadata));
    EXPECT_EQ(header.size(), tensors.size() + 1);

    const std::string data = bytes.substr(8 + header_len);
    std::vector<std::pair<std::uint64_t, std::uint64_t>> ranges;
    for (const auto& [name, t] : tensors) {
      SCOPED_TRACE(name);
      ASSERT_TRUE(header.contains(name));
      const nlohmann::json& info = header.at(name);
      EXPECT_EQ(info.at("dtype"), "F32");
      EXPECT_EQ(info.at("shape").get<std::vector<std::int64_t>>(), t.shape);
      const auto offsets = info.at("data_offsets").get<std::vector<std::uint64_t>>();
      ASSERT_EQ(offsets.size(), 2U);
      ASSERT_LE(offsets[0], offsets[1]);
      ASSERT_LE(offsets[1], data.size());
      EXPECT_EQ(offsets[1] - offsets[0], t.data.size() * 4);
      EXPECT_EQ(data.substr(offsets[0], offsets[1] - offsets[0]), float_bytes(t.data));
      ranges.emplace_back(offsets[0], offsets[1]);
    }
    // Contiguous, in order, covering the data section exactly.
    std::sort(ranges.begin(), ranges.end());
    std::uint64_t next = 0;
    for (const auto& [begin, finish] : ranges) {
      EXPECT_EQ(begin, next);
      next = finish;
    }
    EXPECT_EQ(next, data.size());
    // And the library reads back what it wrote.
    const fb::SafetensorsFile back = fb::read_safetensors(path);
    EXPECT_TRUE(identical(back.tensors, tensors));
    EXPECT_EQ(back.metadata, metadata);
  }
}

TEST(Safetensors, WriteRefusesShapeThatDoesNotMatchData) {
  fb::TensorMap tensors;
  tensors["bad"] = fb::Tensor{{3}, {1.0F, 2.0F}};
  const std::string path = fbtest::temp_dir("weights_write_bad") + "/bad.safetensors";
  EXPECT_TRUE(contains(error_of([&] { fb::write_safetensors(path, tensors, {}); }), "bad"));
  EXPECT_FALSE(fs::exists(path));
}

TEST(Safetensors, NoMetadataWritesNoMetadataEntry) {
  fb::TensorMap tensors;
  tensors["x"] = fb::Tensor{{2}, {1.0F, 2.0F}};
  const std::string path = fbtest::temp_dir("weights_no_meta") + "/x.safetensors";
  fb::write_safetensors(path, tensors, {});
  const std::string bytes = fbtest::read_bytes(path);
  EXPECT_EQ(bytes.find("__metadata__"), std::string::npos);
  const fb::SafetensorsFile back = fb::read_safetensors(path);
  EXPECT_TRUE(back.metadata.empty());
  EXPECT_TRUE(identical(back.tensors, tensors));
}

// ---------------------------------------------------------------------------------------------
// 3. torch.save checkpoints

TEST(TorchCheckpoint, HandMadeCheckpointLoadsIdentically) {
  const fb::ModelConfig config = fb::registry_model("SIFT+Boost-F");
  const fb::TensorMap tensors = fb::random_weights(config, 5);
  const std::string dir = fbtest::temp_dir("weights_pth");
  const std::string named = dir + "/SIFT+Boost-F.pth";
  fbtest::write_bytes(named, fbtest::make_torch_checkpoint(tensors));

  EXPECT_TRUE(identical(fb::read_torch_checkpoint(named), tensors));

  const fb::LoadedModel m = fb::load_model(named);
  // The registry's configuration, with the authors' recipe: L2 SIFT from COLMAP's bytes.
  fb::ModelConfig authors = config;
  authors.descriptor_input = fb::DescriptorInput::kL2FromRootSiftBytes;
  EXPECT_EQ(m.config.to_json(), authors.to_json());
  EXPECT_EQ(m.weights_path, named);
  EXPECT_TRUE(identical(m.tensors, tensors));

  const fb::Booster direct = fb::Booster::from_tensors(config, tensors);
  const Inputs in = random_inputs(config, 33, 2);
  EXPECT_TRUE(bitwise_equal(fb::Booster::load(named).boost(in.geometry, in.descriptors),
                            direct.boost(in.geometry, in.descriptors)));

  // Without a registry file name, the configuration must be given.
  const std::string anonymous = dir + "/weights.pth";
  fbtest::write_bytes(anonymous, fbtest::make_torch_checkpoint(tensors));
  const std::string message = error_of([&] { fb::load_model(anonymous); });
  EXPECT_TRUE(contains(message, "--model_config"));
  EXPECT_TRUE(contains(message, "weights.pth"));
  EXPECT_TRUE(contains(error_of([&] { fb::Booster::load(anonymous); }), "--model_config"));

  const fb::LoadedModel given = fb::load_model(anonymous, "SIFT+Boost-F");
  EXPECT_EQ(given.config.to_json(), authors.to_json());
  EXPECT_TRUE(identical(given.tensors, tensors));
  EXPECT_TRUE(
      bitwise_equal(fb::Booster::load(anonymous, "SIFT+Boost-F").boost(in.geometry, in.descriptors),
                    direct.boost(in.geometry, in.descriptors)));
}

TEST(TorchCheckpoint, FileNamePicksTheRegistryConfiguration) {
  const fb::ModelConfig config = fb::registry_model("SIFT+Boost-B");
  ASSERT_TRUE(config.binary);
  const fb::TensorMap tensors = fb::random_weights(config, 9);
  const std::string path = fbtest::temp_dir("weights_pth_b") + "/SIFT+Boost-B.pth";
  fbtest::write_bytes(path, fbtest::make_torch_checkpoint(tensors));
  const fb::LoadedModel m = fb::load_model(path);
  EXPECT_EQ(m.config.name, "SIFT+Boost-B");
  fb::ModelConfig authors = config;
  authors.descriptor_input = fb::DescriptorInput::kL2FromRootSiftBytes;
  EXPECT_EQ(m.config.to_json(), authors.to_json());
  const fb::Booster booster = fb::Booster::load(path);
  EXPECT_EQ(booster.config().output_dim, 256);
  // An explicit configuration overrides the file name: these weights do not fit SIFT+Boost-F.
  const std::string message = error_of([&] { fb::Booster::load(path, "SIFT+Boost-F"); });
  EXPECT_TRUE(contains(message, "final_proj.weight"));
}

TEST(TorchCheckpoint, StateDictWrapperIsAccepted) {
  fb::TensorMap tensors;
  tensors["a"] = fb::Tensor{{2, 2}, {1.0F, 2.0F, 3.0F, 4.0F}};
  tensors["b"] = fb::Tensor{{3}, {5.0F, 6.0F, 7.0F}};
  const std::string inner = fbtest::pickle_state_dict(tensors);
  ASSERT_EQ(inner.substr(0, 2), "\x80\x02");
  ASSERT_EQ(inner.back(), '.');
  // {"state_dict": OrderedDict(...)}, as training scripts often save.
  std::string wrapped = "\x80\x02";
  wrapped += '}';
  pickle_unicode(wrapped, "state_dict");
  wrapped += inner.substr(2, inner.size() - 3);
  wrapped += "s.";
  const std::string path = fbtest::temp_dir("weights_wrapped") + "/wrapped.pth";
  fbtest::write_bytes(path, fbtest::make_torch_checkpoint(tensors, wrapped));
  EXPECT_TRUE(identical(fb::read_torch_checkpoint(path), tensors));
}

// ---------------------------------------------------------------------------------------------
// 4. The restricted pickle reader

TEST(RestrictedPickle, RefusesOsSystemGlobal) {
  const std::string dir = fbtest::temp_dir("weights_pickle_os");
  const std::string marker = dir + "/pwned";
  std::string p = "\x80\x02";
  p += "cos\nsystem\n(";
  pickle_unicode(p, "touch " + marker);
  p += "tR.";
  const std::string path = write_checkpoint(dir, "evil.pth", p);
  EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "os.system"));
  EXPECT_TRUE(contains(error_of([&] { fb::Booster::load(path, "SIFT+Boost-F"); }), "os.system"));
  EXPECT_FALSE(fs::exists(marker));
}

TEST(RestrictedPickle, RefusesOsSystemViaStackGlobal) {
  std::string p = "\x80\x04";
  p += '\x8c';
  p += '\x02';
  p += "os";
  p += '\x8c';
  p += '\x06';
  p += "system";
  p += '\x93';  // STACK_GLOBAL
  p += "N\x85R.";
  const std::string path = write_checkpoint(fbtest::temp_dir("weights_pickle_stack"), "e.pth", p);
  EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "os.system"));
}

TEST(RestrictedPickle, RefusesBuiltinsEval) {
  std::string p = "\x80\x02";
  p += "cbuiltins\neval\n(";
  pickle_unicode(p, "1+1");
  p += "tR.";
  const std::string path = write_checkpoint(fbtest::temp_dir("weights_pickle_eval"), "e.pth", p);
  EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "builtins.eval"));
}

TEST(RestrictedPickle, RefusesUnsupportedOpcodesNamingTheOffset) {
  const std::string dir = fbtest::temp_dir("weights_pickle_opcodes");
  {  // INST 'i' at byte offset 3
    std::string p = "\x80\x02";
    p += "(ios\nsystem\n.";
    const std::string path = write_checkpoint(dir, "inst.pth", p);
    const std::string message = error_of([&] { fb::read_torch_checkpoint(path); });
    EXPECT_TRUE(contains(message, "0x69"));
    EXPECT_TRUE(contains(message, "byte offset 3"));
  }
  {  // NEWOBJ 0x81 after an allowed global and an empty tuple
    std::string p = "\x80\x02";
    p += "ccollections\nOrderedDict\n)";
    const std::size_t offset = p.size();
    p += '\x81';
    p += '.';
    const std::string path = write_checkpoint(dir, "newobj.pth", p);
    const std::string message = error_of([&] { fb::read_torch_checkpoint(path); });
    EXPECT_TRUE(contains(message, "0x81"));
    EXPECT_TRUE(contains(message, "byte offset " + std::to_string(offset)));
  }
  {  // REDUCE of the allowed OrderedDict with arguments is still refused
    std::string p = "\x80\x02";
    p += "ccollections\nOrderedDict\n(K\x01tR.";
    const std::string path = write_checkpoint(dir, "args.pth", p);
    EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "OrderedDict"));
  }
}

TEST(RestrictedPickle, RefusesNonFloatStorages) {
  fb::TensorMap tensors;
  tensors["w"] = fb::Tensor{{2}, {1.0F, 2.0F}};
  const std::string good = fbtest::pickle_state_dict(tensors);
  ASSERT_NE(good.find("ctorch\nFloatStorage\n"), std::string::npos);
  const std::string dir = fbtest::temp_dir("weights_pickle_storage");
  for (const std::string type : {"HalfStorage", "LongStorage", "DoubleStorage"}) {
    SCOPED_TRACE(type);
    const std::string p = replace_all(good, "ctorch\nFloatStorage\n", "ctorch\n" + type + "\n");
    const std::string path = write_checkpoint(dir, type + ".pth", p);
    const std::string message = error_of([&] { fb::read_torch_checkpoint(path); });
    EXPECT_TRUE(contains(message, "torch." + type));
    EXPECT_TRUE(contains(message, "float32"));
  }
  // The unmodified pickle loads: the refusal is about the storage type alone.
  EXPECT_TRUE(
      identical(fb::read_torch_checkpoint(write_checkpoint(dir, "float.pth", good)), tensors));
}

TEST(RestrictedPickle, RefusesWhatIsNotAStateDict) {
  const std::string dir = fbtest::temp_dir("weights_pickle_notdict");
  {
    std::string p = "\x80\x02";
    p += "]q";
    p += '\x00';
    p += "(K\x01K\x02"
         "e.";
    const std::string path = write_checkpoint(dir, "list.pth", p);
    EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "not a state_dict"));
  }
  {
    std::string p = "\x80\x02";
    p += "}.";
    const std::string path = write_checkpoint(dir, "empty.pth", p);
    EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "not a state_dict"));
  }
  {  // A dict of integers, not tensors
    std::string p = "\x80\x02";
    p += "}(";
    pickle_unicode(p, "w");
    p += "K\x01u.";
    const std::string path = write_checkpoint(dir, "ints.pth", p);
    EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "not a state_dict"));
  }
  {  // Two values left on the stack
    std::string p = "\x80\x02";
    p += "}}.";
    const std::string path = write_checkpoint(dir, "two.pth", p);
    EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "2 values"));
  }
  {  // Truncated pickle: no STOP
    std::string p = fbtest::pickle_state_dict({{"w", fb::Tensor{{2}, {1.0F, 2.0F}}}});
    p.resize(p.size() / 2);
    const std::string path = write_checkpoint(dir, "cut.pth", p);
    EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "truncated"));
  }
}

// ---------------------------------------------------------------------------------------------
// 5. Corrupt and truncated files

TEST(CorruptFiles, SafetensorsHeaderProblems) {
  const std::string dir = fbtest::temp_dir("weights_corrupt_st");
  const std::string path = dir + "/bad.safetensors";
  const std::string data = float_bytes({1.0F, 2.0F});
  auto message_for = [&](const std::string& bytes) {
    fbtest::write_bytes(path, bytes);
    return error_of([&] { fb::read_safetensors(path); });
  };
  const std::string valid_header = R"({"alpha":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})";
  // The valid file loads: each corruption below is what breaks it.
  fbtest::write_bytes(path, safetensors_bytes(valid_header, data));
  const fb::SafetensorsFile ok = fb::read_safetensors(path);
  EXPECT_EQ(ok.tensors.at("alpha").data, (std::vector<float>{1.0F, 2.0F}));

  EXPECT_TRUE(contains(message_for(std::string("\x10\x00\x00", 3)), "truncated"));
  EXPECT_TRUE(contains(message_for(""), "truncated"));
  {  // cut inside the header
    const std::string full = safetensors_bytes(valid_header, data);
    EXPECT_TRUE(contains(message_for(full.substr(0, 8 + valid_header.size() / 2)), "header"));
  }
  {  // header length larger than the file
    std::string bytes = safetensors_bytes(valid_header, data);
    bytes[2] = '\x01';  // + 65536
    EXPECT_TRUE(contains(message_for(bytes), "header length"));
    std::string huge = bytes;
    for (std::size_t i = 0; i < 8; ++i) huge[i] = '\xff';
    EXPECT_TRUE(contains(message_for(huge), "header length"));
  }
  EXPECT_TRUE(contains(message_for(safetensors_bytes("{\"alpha\": {", data)), "not valid JSON"));
  EXPECT_TRUE(contains(message_for(safetensors_bytes("[1, 2]", data)), "not a JSON object"));
  // Offsets and shapes must be integers: a float is refused, not truncated or wrapped.
  EXPECT_TRUE(contains(
      message_for(safetensors_bytes(
          R"({"alpha": {"dtype": "F32", "shape": [2], "data_offsets": [1e30, 8]}})", data)),
      "non-negative integers"));
  EXPECT_TRUE(
      contains(message_for(safetensors_bytes(
                   R"({"alpha": {"dtype": "F32", "shape": [2.5], "data_offsets": [0, 8]}})", data)),
               "non-negative integers"));
  {
    const std::string m = message_for(
        safetensors_bytes(R"({"alpha":{"dtype":"F16","shape":[4],"data_offsets":[0,8]}})", data));
    EXPECT_TRUE(contains(m, "alpha"));
    EXPECT_TRUE(contains(m, "F16"));
  }
  {
    const std::string m = message_for(
        safetensors_bytes(R"({"alpha":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})", data));
    EXPECT_TRUE(contains(m, "alpha"));
    EXPECT_TRUE(contains(m, "offsets"));
  }
  {
    const std::string m = message_for(
        safetensors_bytes(R"({"alpha":{"dtype":"F32","shape":[2],"data_offsets":[8,0]}})", data));
    EXPECT_TRUE(contains(m, "alpha"));
    EXPECT_TRUE(contains(m, "offsets"));
  }
  {
    const std::string m = message_for(
        safetensors_bytes(R"({"alpha":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", data));
    EXPECT_TRUE(contains(m, "alpha"));
    EXPECT_TRUE(contains(m, "holds 8 bytes"));
    EXPECT_TRUE(contains(m, "12"));
  }
  {
    const std::string m =
        message_for(safetensors_bytes(R"({"alpha":{"shape":[2],"data_offsets":[0,8]}})", data));
    EXPECT_TRUE(contains(m, "alpha"));
    EXPECT_TRUE(contains(m, "malformed"));
  }
  {
    const std::string m = message_for(
        safetensors_bytes(R"({"alpha":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}})", data));
    EXPECT_TRUE(contains(m, "alpha"));
    EXPECT_TRUE(contains(m, "negative"));
  }
  {
    const std::string m = message_for(
        safetensors_bytes(R"({"alpha":{"dtype":"F32","shape":[2],"data_offsets":"x"}})", data));
    EXPECT_TRUE(contains(m, "alpha"));
  }
  {
    const std::string m = message_for(safetensors_bytes(
        R"({"__metadata__":{"k":3},"alpha":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})",
        data));
    EXPECT_TRUE(contains(m, "'k'"));
  }
  EXPECT_TRUE(contains(error_of([&] { fb::read_safetensors(dir + "/absent.safetensors"); }),
                       "absent.safetensors"));
}

TEST(CorruptFiles, TruncatedCheckpointIsRefused) {
  const fb::ModelConfig config = small_config();
  const std::string zip = fbtest::make_torch_checkpoint(fb::random_weights(config, 1));
  const std::string dir = fbtest::temp_dir("weights_corrupt_pth");
  const std::string path = dir + "/SIFT+Boost-F.pth";
  for (const std::size_t length :
       {zip.size() / 2, zip.size() - 1, std::size_t{21}, std::size_t{0}}) {
    SCOPED_TRACE("length " + std::to_string(length));
    fbtest::write_bytes(path, zip.substr(0, length));
    EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), path));
    EXPECT_FALSE(error_of([&] { fb::Booster::load(path); }).empty());
  }
  fbtest::write_bytes(path, "not a zip at all, just some text long enough to scan");
  EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "zip"));
}

TEST(CorruptFiles, CheckpointCrcMismatchIsRefused) {
  fb::TensorMap tensors;
  tensors["first"] = fb::Tensor{{4}, {1.0F, 2.0F, 3.0F, 4.0F}};
  tensors["second"] = fb::Tensor{{2}, {5.0F, 6.0F}};
  std::string zip = fbtest::make_torch_checkpoint(tensors);
  const std::string dir = fbtest::temp_dir("weights_crc");
  const std::string path = dir + "/crc.pth";
  fbtest::write_bytes(path, zip);
  ASSERT_TRUE(identical(fb::read_torch_checkpoint(path), tensors));
  // The first occurrence of the entry name is its local header; its data follows the name.
  const std::string entry = "archive/data/0";
  const std::size_t name_pos = zip.find(entry);
  ASSERT_NE(name_pos, std::string::npos);
  const std::size_t data_pos = name_pos + entry.size();
  ASSERT_EQ(zip.substr(data_pos, 16), float_bytes(tensors["first"].data));
  zip[data_pos + 5] = static_cast<char>(zip[data_pos + 5] ^ 0x5A);
  fbtest::write_bytes(path, zip);
  const std::string message = error_of([&] { fb::read_torch_checkpoint(path); });
  EXPECT_TRUE(contains(message, "CRC"));
  EXPECT_TRUE(contains(message, entry));
}

TEST(CorruptFiles, CheckpointMissingPiecesAreRefused) {
  const std::string dir = fbtest::temp_dir("weights_missing_pieces");
  fb::TensorMap tensors;
  tensors["w"] = fb::Tensor{{3}, {1.0F, 2.0F, 3.0F}};
  {  // no data.pkl
    const std::string path = dir + "/nopkl.pth";
    fbtest::write_bytes(path, fbtest::make_zip({{"archive/version", "3\n"}}));
    EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "data.pkl"));
  }
  {  // storage entry absent
    const std::string path = dir + "/nostorage.pth";
    fbtest::write_bytes(
        path, fbtest::make_zip({{"archive/data.pkl", fbtest::pickle_state_dict(tensors)}}));
    EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "archive/data/0"));
  }
  {  // storage shorter than the pickle says
    const std::string path = dir + "/short.pth";
    fbtest::write_bytes(path,
                        checkpoint_with(fbtest::pickle_state_dict(tensors), {{"0", {1.0F, 2.0F}}}));
    const std::string message = error_of([&] { fb::read_torch_checkpoint(path); });
    EXPECT_TRUE(contains(message, "storage '0'"));
    EXPECT_TRUE(contains(message, "'w'"));
  }
}

// ---------------------------------------------------------------------------------------------
// 6. Shape and key checks

class ShapeChecks : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = small_config();
    tensors_ = fb::random_weights(config_, 4);
    dir_ = fbtest::temp_dir(std::string("weights_shapes_") +
                            ::testing::UnitTest::GetInstance()->current_test_info()->name());
  }

  // The message each entry point gives for `tensors`: save_model, from_tensors, and
  // Booster::load of a safetensors file and a .pth checkpoint of them.
  std::vector<std::string> messages(const fb::TensorMap& tensors) {
    std::vector<std::string> out;
    const std::string st = dir_ + "/model.safetensors";
    fs::remove(st);
    out.push_back(error_of([&] { fb::save_model(st, config_, tensors); }));
    EXPECT_FALSE(fs::exists(st)) << "save_model wrote refused weights";
    out.push_back(error_of([&] { fb::Booster::from_tensors(config_, tensors); }));
    fb::write_safetensors(st, tensors, {{"featurebooster_config", config_.to_json().dump()}});
    out.push_back(error_of([&] { fb::Booster::load(st); }));
    const std::string json_path = dir_ + "/config.json";
    fbtest::write_bytes(json_path, config_.to_json().dump());
    const std::string pth = dir_ + "/weights.pth";
    fbtest::write_bytes(pth, fbtest::make_torch_checkpoint(tensors));
    out.push_back(error_of([&] { fb::Booster::load(pth, json_path); }));
    return out;
  }

  fb::ModelConfig config_;
  fb::TensorMap tensors_;
  std::string dir_;
};

TEST_F(ShapeChecks, ValidWeightsPassEveryEntryPoint) {
  const std::string st = dir_ + "/model.safetensors";
  fb::save_model(st, config_, tensors_);
  const std::string json_path = dir_ + "/config.json";
  fbtest::write_bytes(json_path, config_.to_json().dump());
  const std::string pth = dir_ + "/weights.pth";
  fbtest::write_bytes(pth, fbtest::make_torch_checkpoint(tensors_));
  const Inputs in = random_inputs(config_, 20, 8);
  const fb::RowMatrixXf want =
      fb::Booster::from_tensors(config_, tensors_).boost(in.geometry, in.descriptors);
  EXPECT_TRUE(bitwise_equal(fb::Booster::load(st).boost(in.geometry, in.descriptors), want));
  EXPECT_TRUE(
      bitwise_equal(fb::Booster::load(pth, json_path).boost(in.geometry, in.descriptors), want));
}

TEST_F(ShapeChecks, WrongShapeNamesTensorAndBothShapes) {
  fb::TensorMap t = tensors_;
  ASSERT_EQ(t.at("final_proj.weight").shape, (std::vector<std::int64_t>{128, 128}));
  t["final_proj.weight"] = fb::Tensor{{128, 64}, std::vector<float>(128 * 64, 0.25F)};
  for (const std::string& m : messages(t)) {
    EXPECT_TRUE(contains(m, "final_proj.weight"));
    EXPECT_TRUE(contains(m, "[128, 64]"));
    EXPECT_TRUE(contains(m, "[128, 128]"));
  }
  // A transposed weight has the right size but the wrong shape.
  fb::TensorMap transposed = tensors_;
  transposed["kenc.encoder.0.weight"].shape = {4, 32};
  for (const std::string& m : messages(transposed)) {
    EXPECT_TRUE(contains(m, "kenc.encoder.0.weight"));
    EXPECT_TRUE(contains(m, "[4, 32]"));
    EXPECT_TRUE(contains(m, "[32, 4]"));
  }
}

TEST_F(ShapeChecks, MissingTensorIsNamed) {
  fb::TensorMap t = tensors_;
  ASSERT_EQ(t.erase("attn_proj.layers.0.attn.key.bias"), 1U);
  for (const std::string& m : messages(t)) {
    EXPECT_TRUE(contains(m, "attn_proj.layers.0.attn.key.bias"));
  }
}

TEST_F(ShapeChecks, ExtraTensorIsNamed) {
  fb::TensorMap t = tensors_;
  t["attn_proj.layers.1.attn.key.bias"] = fb::Tensor{{128}, std::vector<float>(128, 0.0F)};
  for (const std::string& m : messages(t)) {
    EXPECT_TRUE(contains(m, "attn_proj.layers.1.attn.key.bias"));
    EXPECT_TRUE(contains(m, "does not use"));
  }
}

// ---------------------------------------------------------------------------------------------
// 7. Storage offsets and strides

TEST(TorchCheckpoint, StridedViewsAreGatheredRowMajor) {
  // One storage of 12 floats, S[i] = 10 + i, seen through several views.
  std::vector<float> storage(12);
  for (std::size_t i = 0; i < storage.size(); ++i) storage[i] = 10.0F + static_cast<float>(i);
  std::vector<View> views;
  // A 4x3 row-major matrix M seen transposed: shape (3, 4), stride (1, 3).
  views.push_back({"transposed", "0", 12, 0, {3, 4}, {1, 3}});
  // A column of M (offset 1, stride 3).
  views.push_back({"column", "0", 12, 1, {4}, {3}});
  // A 2x2 block of M at row 1, column 1: offset 4, stride (3, 1).
  views.push_back({"block", "0", 12, 4, {2, 2}, {3, 1}});
  // A broadcast row (stride 0) and a 0-d scalar.
  views.push_back({"broadcast", "0", 12, 2, {2, 3}, {0, 1}});
  views.push_back({"scalar", "0", 12, 11, {}, {}});
  // 3-D, permuted strides, with an offset into a second storage.
  std::vector<float> other(9);
  for (std::size_t i = 0; i < other.size(); ++i) other[i] = -static_cast<float>(i);
  views.push_back({"cube", "1", 9, 1, {2, 2, 2}, {1, 4, 2}});
  const std::string path = fbtest::temp_dir("weights_strides") + "/views.pth";
  fbtest::write_bytes(path, checkpoint_with(pickle_views(views), {{"0", storage}, {"1", other}}));

  const fb::TensorMap got = fb::read_torch_checkpoint(path);
  ASSERT_EQ(got.size(), views.size());
  EXPECT_EQ(got.at("transposed").shape, (std::vector<std::int64_t>{3, 4}));
  EXPECT_EQ(got.at("transposed").data,
            (std::vector<float>{10, 13, 16, 19, 11, 14, 17, 20, 12, 15, 18, 21}));
  EXPECT_EQ(got.at("column").data, (std::vector<float>{11, 14, 17, 20}));
  EXPECT_EQ(got.at("block").data, (std::vector<float>{14, 15, 17, 18}));
  EXPECT_EQ(got.at("broadcast").data, (std::vector<float>{12, 13, 14, 12, 13, 14}));
  EXPECT_TRUE(got.at("scalar").shape.empty());
  EXPECT_EQ(got.at("scalar").data, (std::vector<float>{21}));
  // cube[i][j][k] = other[1 + i + 4j + 2k]
  EXPECT_EQ(got.at("cube").data, (std::vector<float>{-1, -3, -5, -7, -2, -4, -6, -8}));
}

TEST(TorchCheckpoint, TransposedWeightLoadsIntoTheNetwork) {
  // A checkpoint whose final_proj.weight is stored transposed (as after W.t().contiguous()
  // was skipped): the loader must gather it to the same row-major values.
  const fb::ModelConfig config = small_config();
  const fb::TensorMap tensors = fb::random_weights(config, 12);
  std::vector<View> views;
  std::vector<std::pair<std::string, std::vector<float>>> storages;
  int key = 0;
  for (const auto& [name, t] : tensors) {
    View v{name, std::to_string(key++), static_cast<std::int64_t>(t.data.size()), 0, t.shape, {}};
    std::vector<float> values = t.data;
    if (t.shape.size() == 2) {
      const std::int64_t rows = t.shape[0];
      const std::int64_t cols = t.shape[1];
      // Storage holds the transpose (cols x rows, row-major); the view is (rows, cols), (1, rows).
      for (std::int64_t r = 0; r < rows; ++r) {
        for (std::int64_t c = 0; c < cols; ++c) {
          values[static_cast<std::size_t>(c * rows + r)] =
              t.data[static_cast<std::size_t>(r * cols + c)];
        }
      }
      v.stride = {1, rows};
    } else {
      v.stride = {1};
    }
    views.push_back(v);
    storages.emplace_back(v.storage_key, values);
  }
  const std::string dir = fbtest::temp_dir("weights_transposed");
  const std::string path = dir + "/transposed.pth";
  fbtest::write_bytes(path, checkpoint_with(pickle_views(views), storages));
  EXPECT_TRUE(identical(fb::read_torch_checkpoint(path), tensors));
}

TEST(TorchCheckpoint, ViewsOutsideTheirStorageAreRefused) {
  const std::vector<float> storage{0, 1, 2, 3, 4, 5};
  const std::string dir = fbtest::temp_dir("weights_view_bounds");
  const std::string path = dir + "/bounds.pth";
  auto message_for = [&](const View& v) {
    fbtest::write_bytes(path, checkpoint_with(pickle_views({v}), {{"0", storage}}));
    return error_of([&] { fb::read_torch_checkpoint(path); });
  };
  // In bounds: the last element is storage[5].
  fbtest::write_bytes(
      path, checkpoint_with(pickle_views({{"ok", "0", 6, 1, {5}, {1}}}), {{"0", storage}}));
  EXPECT_EQ(fb::read_torch_checkpoint(path).at("ok").data, (std::vector<float>{1, 2, 3, 4, 5}));

  EXPECT_TRUE(contains(message_for({"past", "0", 6, 1, {2, 3}, {3, 1}}), "'past'"));
  EXPECT_TRUE(contains(message_for({"past", "0", 6, 1, {2, 3}, {3, 1}}), "storage"));
  EXPECT_TRUE(contains(message_for({"offset", "0", 6, 6, {1}, {1}}), "'offset'"));
  EXPECT_TRUE(contains(message_for({"stride", "0", 6, 0, {3}, {3}}), "'stride'"));
  EXPECT_TRUE(contains(message_for({"negoff", "0", 6, -1, {2}, {1}}), "'negoff'"));
  EXPECT_TRUE(contains(message_for({"negstride", "0", 6, 5, {2}, {-1}}), "'negstride'"));
  EXPECT_TRUE(contains(message_for({"negsize", "0", 6, 0, {-2}, {1}}), "'negsize'"));
  EXPECT_TRUE(contains(message_for({"rank", "0", 6, 0, {2, 3}, {1}}), "rank"));
  // The pickle's storage size must match the archive entry.
  EXPECT_TRUE(contains(message_for({"numel", "0", 7, 0, {2}, {1}}), "storage '0'"));
}

// ---------------------------------------------------------------------------------------------
// Library bugs found while writing these tests. They crash or read out of bounds today, so
// they are disabled; enable each once the library is fixed.

// torch_checkpoint.cpp gather(): (shape - 1) * stride overflows int64 and wraps to 0, so the
// bounds check passes and the copy reads storage[2^61] (SIGSEGV; UBSan: signed overflow).
TEST(KnownBugs, HugeStrideIsRefusedNotWrapped) {
  const std::string path = fbtest::temp_dir("weights_bug_stride") + "/stride.pth";
  fbtest::write_bytes(
      path, checkpoint_with(pickle_views({{"t", "0", 6, 0, {9}, {std::int64_t{1} << 61}}}),
                            {{"0", std::vector<float>(6, 1.0F)}}));
  EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "'t'"));
}

// pickle_state_dict.cpp: nesting is unbounded (each TUPLE1 byte adds a level) and the Value
// tree is freed recursively: a few hundred kB of 0x85 overflow the stack.
TEST(KnownBugs, DeeplyNestedPickleIsRefusedWithoutStackOverflow) {
  std::string p = "\x80\x02";
  p += 'N';
  p += std::string(1000000, '\x85');  // TUPLE1
  p += '.';
  const std::string path = write_checkpoint(fbtest::temp_dir("weights_bug_nest"), "nest.pth", p);
  EXPECT_FALSE(error_of([&] { fb::read_torch_checkpoint(path); }).empty());
}

// network.cpp Binder::take() compares shapes only and then maps shape-many floats over the
// tensor's data: a Tensor whose data is shorter than its shape is read out of bounds by
// from_tensors and by save_model (before write_safetensors would refuse it).
TEST(KnownBugs, TensorDataShorterThanShapeIsRefused) {
  const fb::ModelConfig config = small_config();
  fb::TensorMap tensors = fb::random_weights(config, 1);
  tensors["final_proj.weight"].data = std::vector<float>(10, 0.5F);
  EXPECT_TRUE(
      contains(error_of([&] { fb::Booster::from_tensors(config, tensors); }), "final_proj.weight"));
  const std::string path = fbtest::temp_dir("weights_bug_short") + "/short.safetensors";
  EXPECT_TRUE(
      contains(error_of([&] { fb::save_model(path, config, tensors); }), "final_proj.weight"));
}

// pickle_state_dict.cpp: shared_ptr cycles (a list appended to itself through the memo) are
// never freed; LeakSanitizer fails the process at exit. Passes without a sanitizer.
TEST(KnownBugs, SelfReferencingPickleDoesNotLeak) {
  std::string p = "\x80\x02";
  p += "]q";
  p += '\0';
  p += 'h';
  p += '\0';
  p += "a.";  // EMPTY_LIST, BINPUT 0, BINGET 0, APPEND: the list contains itself
  const std::string path = write_checkpoint(fbtest::temp_dir("weights_bug_cycle"), "cycle.pth", p);
  EXPECT_TRUE(contains(error_of([&] { fb::read_torch_checkpoint(path); }), "not a state_dict"));
}

}  // namespace
