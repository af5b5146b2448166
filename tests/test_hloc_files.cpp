// hloc's HDF5 features and matches files: export, import, round trips and what is refused.

#include <hdf5.h>

#include <algorithm>
#include <cstring>
#include <filesystem>

#include "colmap_fixture.hpp"
#include "featurebooster/colmap/hloc_files.hpp"
#include "featurebooster/colmap/steps.hpp"

namespace fb = featurebooster;
namespace fs = std::filesystem;

namespace {

// A dataset as the test reads it back: shape, element kind and values (as doubles, which hold
// every float32, uint8 and int32 exactly).
struct H5Data {
  std::vector<hsize_t> dims;
  H5T_class_t type_class = H5T_NO_CLASS;
  std::size_t type_size = 0;
  std::vector<double> values;
};

H5Data read_h5(const std::string& file_path, const std::string& dataset_path) {
  H5Data out;
  const hid_t file = H5Fopen(file_path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  EXPECT_GE(file, 0) << file_path;
  const hid_t d = H5Dopen2(file, dataset_path.c_str(), H5P_DEFAULT);
  EXPECT_GE(d, 0) << dataset_path;
  if (d >= 0) {
    const hid_t space = H5Dget_space(d);
    out.dims.resize(static_cast<std::size_t>(H5Sget_simple_extent_ndims(space)));
    H5Sget_simple_extent_dims(space, out.dims.data(), nullptr);
    out.values.resize(static_cast<std::size_t>(H5Sget_simple_extent_npoints(space)));
    const hid_t type = H5Dget_type(d);
    out.type_class = H5Tget_class(type);
    out.type_size = H5Tget_size(type);
    if (!out.values.empty()) {
      H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.values.data());
    }
    H5Tclose(type);
    H5Sclose(space);
    H5Dclose(d);
  }
  H5Fclose(file);
  return out;
}

// hloc's float16 (what its extractors write by default, as_half=True), as h5py defines it.
hid_t float16_type() {
  const hid_t t = H5Tcopy(H5T_IEEE_F32LE);
  H5Tset_fields(t, 15, 10, 5, 0, 10);
  H5Tset_size(t, 2);
  H5Tset_ebias(t, 15);
  return t;
}

// Writes hloc-style files by hand: datasets at nested paths, any file type.
class H5Writer {
 public:
  explicit H5Writer(const std::string& path)
      : file_(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT)) {
    EXPECT_GE(file_, 0) << path;
  }
  ~H5Writer() { H5Fclose(file_); }
  H5Writer(const H5Writer&) = delete;
  H5Writer& operator=(const H5Writer&) = delete;

  // `values` in C order, converted from double to `file_type`.
  void write(const std::string& path, hid_t file_type, const std::vector<hsize_t>& dims,
             const std::vector<double>& values) {
    const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
    const hid_t d =
        H5Dcreate2(file_, path.c_str(), file_type, space, lcpl, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(d, 0) << path;
    if (!values.empty())
      H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data());
    H5Dclose(d);
    H5Sclose(space);
    H5Pclose(lcpl);
  }

 private:
  hid_t file_;
};

std::vector<double> as_doubles(const fb::RowMatrixXf& m) { return {m.data(), m.data() + m.size()}; }

fbtest::CommandResult colmap_boost(const std::string& args) {
  return fbtest::run_command(fbtest::colmap_boost_path() + " " + args);
}

bool same_blob(const fb::DescriptorBlob& a, const fb::DescriptorBlob& b) {
  return a.rows == b.rows && a.cols == b.cols && a.data == b.data && a.type == b.type;
}

class HlocFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    FB_REQUIRE_COLMAP();
    std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    dir_ = fbtest::temp_dir("hloc-" + name);
    db_ = fbtest::fresh_sift_database(dir_ + "/database.db");
    // A '/' in a name: nested groups in features.h5, '-' in matches.h5's pair names.
    fbtest::exec_sql(db_, "UPDATE images SET name = 'sub/' || name WHERE image_id = 2");
  }
  // A fresh copy of the database (same images, own keypoints) to import into.
  std::string fresh_target(const std::string& name) {
    const std::string target = fbtest::fresh_sift_database(dir_ + "/" + name);
    fbtest::exec_sql(target, "UPDATE images SET name = 'sub/' || name WHERE image_id = 2");
    return target;
  }
  void match(const std::string& db) {
    fb::MatchDatabaseOptions o;
    o.database_path = db;
    ASSERT_GT(fb::match_database(o).num_matches, 0U);
  }
  std::vector<fb::ColmapImage> images() const {
    return fb::ColmapDatabase(db_, fb::ColmapDatabase::Mode::kReadOnly).images();
  }
  // Every pair's matches, by image-id pair.
  static std::map<std::pair<fb::image_t, fb::image_t>, fb::MatchList> all_matches(
      const std::string& db_path) {
    const fb::ColmapDatabase db(db_path, fb::ColmapDatabase::Mode::kReadOnly);
    std::map<std::pair<fb::image_t, fb::image_t>, fb::MatchList> out;
    const auto ims = db.images();
    for (std::size_t a = 0; a < ims.size(); ++a) {
      for (std::size_t b = a + 1; b < ims.size(); ++b) {
        fb::MatchList m = db.read_matches(ims[a].image_id, ims[b].image_id);
        std::sort(m.begin(), m.end());
        if (!m.empty()) out[{ims[a].image_id, ims[b].image_id}] = m;
      }
    }
    return out;
  }
  // Exports `source` and imports it into a fresh database: the same keypoints, descriptors
  // (bytes, type, state) and matches.
  void expect_round_trip(const std::string& source, const std::string& kind) {
    const std::string features = dir_ + "/features.h5";
    const std::string matches = dir_ + "/matches.h5";
    const fb::HlocTransferSummary out = fb::export_hloc_features(source, features, matches);
    EXPECT_EQ(out.descriptor_kind, kind);
    EXPECT_GT(out.num_pairs, 0U);
    const std::string target = fresh_target("target-" + kind + ".db");
    const fb::HlocTransferSummary in = fb::import_hloc_features(target, features, matches);
    EXPECT_EQ(in.descriptor_kind, kind);
    EXPECT_EQ(in.num_keypoints, out.num_keypoints);
    EXPECT_EQ(in.num_pairs, out.num_pairs);
    EXPECT_EQ(in.num_matches, out.num_matches);
    EXPECT_EQ(in.num_skipped_pairs, 0U);
    const auto want = fbtest::all_descriptors(source);
    const auto got = fbtest::all_descriptors(target);
    for (const auto& [id, blob] : want) EXPECT_TRUE(same_blob(got.at(id), blob)) << id;
    const fb::ColmapDatabase s(source, fb::ColmapDatabase::Mode::kReadOnly);
    const fb::ColmapDatabase t(target, fb::ColmapDatabase::Mode::kReadOnly);
    for (const auto& im : s.images()) {
      EXPECT_EQ(s.keypoints(im.image_id), t.keypoints(im.image_id)) << im.name;
    }
    EXPECT_EQ(t.descriptor_state().kind, kind);
    EXPECT_EQ(all_matches(target), all_matches(source));
  }
  // The bytes of every keypoints and descriptors row: what a refused import must not change.
  std::string features_snapshot(const std::string& db) const {
    fbtest::Sql sql(db);
    return sql.text("SELECT group_concat(hex(data)) FROM keypoints") +
           sql.text("SELECT group_concat(hex(data)) FROM descriptors") +
           std::to_string(sql.integer("SELECT COUNT(*) FROM matches"));
  }
  std::string dir_;
  std::string db_;
};

}  // namespace

TEST_F(HlocFiles, ExportWritesHlocsLayoutWithTheHalfPixelShift) {
  match(db_);
  const std::string features = dir_ + "/features.h5";
  const std::string matches = dir_ + "/matches.h5";
  const fb::HlocTransferSummary s = fb::export_hloc_features(db_, features, matches);
  EXPECT_EQ(s.descriptor_kind, "sift_uint8");
  const fb::ColmapDatabase db(db_, fb::ColmapDatabase::Mode::kReadOnly);
  const auto ims = db.images();
  EXPECT_EQ(s.num_images, ims.size());
  for (const auto& im : ims) {
    SCOPED_TRACE(im.name);
    const fb::RowMatrixXf colmap_k = db.keypoints(im.image_id);
    const auto n = static_cast<hsize_t>(colmap_k.rows());
    const H5Data k = read_h5(features, im.name + "/keypoints");  // nested for 'sub/...'
    ASSERT_EQ(k.dims, (std::vector<hsize_t>{n, 2}));
    EXPECT_EQ(k.type_class, H5T_FLOAT);
    EXPECT_EQ(k.type_size, 4U);
    for (hsize_t i = 0; i < n; i += 97) {
      EXPECT_EQ(k.values[2 * i], double(colmap_k(static_cast<Eigen::Index>(i), 0) - 0.5F));
      EXPECT_EQ(k.values[2 * i + 1], double(colmap_k(static_cast<Eigen::Index>(i), 1) - 0.5F));
    }
    const H5Data d = read_h5(features, im.name + "/descriptors");
    ASSERT_EQ(d.dims, (std::vector<hsize_t>{128, n}));  // transposed
    EXPECT_EQ(d.type_class, H5T_INTEGER);
    EXPECT_EQ(d.type_size, 1U);
    const fb::DescriptorBlob blob = db.descriptors(im.image_id);
    EXPECT_EQ(d.values[5 * n + 3], double(blob.data[3 * 128 + 5]));  // row 5 of keypoint 3
    const H5Data size = read_h5(features, im.name + "/image_size");
    EXPECT_EQ(size.values, (std::vector<double>{double(im.width), double(im.height)}));
    EXPECT_EQ(read_h5(features, im.name + "/scales").dims, (std::vector<hsize_t>{n}));
  }
  // sub/view2.png's pair names say sub-view2.png; the smaller image id comes first.
  const fb::MatchList m12 = db.read_matches(ims[0].image_id, ims[1].image_id);
  ASSERT_FALSE(m12.empty());
  const std::string pair = ims[0].name + "/sub-" + ims[1].name.substr(4);
  const H5Data m0 = read_h5(matches, pair + "/matches0");
  const H5Data s0 = read_h5(matches, pair + "/matching_scores0");
  EXPECT_EQ(m0.type_class, H5T_INTEGER);
  EXPECT_EQ(m0.type_size, 4U);
  EXPECT_EQ(s0.type_class, H5T_FLOAT);
  ASSERT_EQ(m0.dims,
            (std::vector<hsize_t>{static_cast<hsize_t>(db.keypoints(ims[0].image_id).rows())}));
  std::size_t matched = 0;
  for (std::size_t i = 0; i < m0.values.size(); ++i) {
    EXPECT_EQ(s0.values[i], m0.values[i] == -1 ? 0.0 : 1.0);
    matched += m0.values[i] == -1 ? 0 : 1;
  }
  EXPECT_EQ(matched, m12.size());
  EXPECT_EQ(m0.values[m12[0][0]], m12[0][1]);
  for (const auto& entry : fs::directory_iterator(dir_)) {
    EXPECT_EQ(entry.path().filename().string().find(".tmp-"), std::string::npos) << entry.path();
  }
}

TEST_F(HlocFiles, RawSiftRoundTripGivesIdenticalKeypointsDescriptorsAndMatches) {
  match(db_);
  expect_round_trip(db_, "sift_uint8");
}

TEST_F(HlocFiles, BoostedFloatAndBinaryRoundTrip) {
  for (const std::string base : {"SIFT+Boost-F", "SIFT+Boost-B"}) {
    SCOPED_TRACE(base);
    const std::string boosted = dir_ + "/" + base + ".db";
    fb::BoostDatabaseOptions o;
    o.database_path = db_;
    o.output_database_path = boosted;
    o.model = fbtest::self_made_sift_model(dir_, base);
    fb::boost_database(o);
    match(boosted);
    const bool binary = base == "SIFT+Boost-B";
    expect_round_trip(boosted, binary ? "binary" : "float32");
    // Float32 rows of the model's width; binary ones 0 / 1, one row per bit.
    const std::string name = images().front().name;
    const H5Data d = read_h5(dir_ + "/features.h5", name + "/descriptors");
    EXPECT_EQ(d.type_class, H5T_FLOAT);
    EXPECT_EQ(d.type_size, 4U);
    EXPECT_EQ(d.dims[0],
              static_cast<hsize_t>(fb::ColmapDatabase(boosted, fb::ColmapDatabase::Mode::kReadOnly)
                                       .descriptor_state()
                                       .width));
    if (binary) {
      EXPECT_TRUE(std::all_of(d.values.begin(), d.values.end(),
                              [](double v) { return v == 0.0 || v == 1.0; }));
    }
  }
}

TEST_F(HlocFiles, ImportsHalfPrecisionSuperPointStyleFilesAndHlocPairNames) {
  const auto ims = images();
  const std::string features = dir_ + "/superpoint.h5";
  const std::string matches = dir_ + "/matches.h5";
  const hid_t half = float16_type();
  {
    H5Writer w(features);
    for (std::size_t i = 0; i < ims.size(); ++i) {
      const Eigen::Index n = 50 + static_cast<Eigen::Index>(i);
      const fb::RowMatrixXf k =
          (fbtest::uniform_matrix(n, 2, static_cast<unsigned>(7 + i)).array() + 1.0F) * 100.0F;
      w.write(ims[i].name + "/keypoints", half, {hsize_t(n), 2}, as_doubles(k));
      w.write(ims[i].name + "/descriptors", half, {256, hsize_t(n)},
              as_doubles(fbtest::uniform_matrix(256, n, static_cast<unsigned>(3 + i))));
      w.write(ims[i].name + "/scores", half, {hsize_t(n)}, std::vector<double>(n, 0.5));
      w.write(ims[i].name + "/image_size", H5T_STD_I64LE, {2},
              {double(ims[i].width), double(ims[i].height)});
    }
  }
  {
    // hloc's writer: int16 matches0, float16 scores; one pair in the older '_' form.
    H5Writer w(matches);
    std::vector<double> m(50, -1.0);
    m[0] = 3;
    m[7] = 50;  // the last keypoint of image 2 (51 keypoints)
    w.write(ims[0].name + "/sub-" + ims[1].name.substr(4) + "/matches0", H5T_STD_I16LE, {50}, m);
    w.write(ims[0].name + "/sub-" + ims[1].name.substr(4) + "/matching_scores0", half, {50},
            std::vector<double>(50, 0.25));
    std::vector<double> legacy(52, -1.0);
    legacy[51] = 0;
    w.write(ims[2].name + "_" + ims[3].name + "/matches0", H5T_STD_I32LE, {52}, legacy);
    w.write("query.jpg/" + ims[0].name + "/matches0", H5T_STD_I32LE, {1}, {0});
  }
  H5Tclose(half);
  const fb::HlocTransferSummary s = fb::import_hloc_features(db_, features, matches);
  EXPECT_EQ(s.descriptor_kind, "float32");
  EXPECT_EQ(s.num_pairs, 2U);
  EXPECT_EQ(s.num_matches, 3U);
  EXPECT_EQ(s.num_skipped_pairs, 1U);  // query.jpg is not in the database
  const fb::ColmapDatabase db(db_, fb::ColmapDatabase::Mode::kReadOnly);
  const H5Data k = read_h5(features, ims[0].name + "/keypoints");
  const fb::RowMatrixXf stored = db.keypoints(ims[0].image_id);
  ASSERT_EQ(stored.cols(), 2);  // new positions: the file's 2 columns
  EXPECT_FLOAT_EQ(stored(4, 1), static_cast<float>(k.values[9]) + 0.5F);
  const fb::DescriptorBlob blob = db.descriptors(ims[0].image_id);
  EXPECT_EQ(blob.cols, 256 * 4);
  EXPECT_EQ(db.descriptor_state().kind, "float32");
  EXPECT_EQ(db.read_matches(ims[0].image_id, ims[1].image_id), (fb::MatchList{{0, 3}, {7, 50}}));
  EXPECT_EQ(db.read_matches(ims[3].image_id, ims[2].image_id), (fb::MatchList{{0, 51}}));
}

TEST_F(HlocFiles, RefusesMissingImagesWrongTypesAndShapesAndChangesNothing) {
  match(db_);
  const auto ims = images();
  const std::string before = features_snapshot(db_);
  // A file of good features for every image but `skip`, with `bad` given instead for image 1.
  const auto write = [&](const std::string& path, std::size_t skip, hid_t descriptor_type,
                         bool transposed) {
    H5Writer w(path);
    for (std::size_t i = 0; i < ims.size(); ++i) {
      if (i == skip) continue;
      const hsize_t n = 10;
      w.write(ims[i].name + "/keypoints", H5T_IEEE_F32LE, {n, 2}, std::vector<double>(20, 1.0));
      const hid_t type = i == 1 ? descriptor_type : H5T_IEEE_F32LE;
      const std::vector<hsize_t> dims =
          i == 1 && !transposed ? std::vector<hsize_t>{n, 64} : std::vector<hsize_t>{64, n};
      w.write(ims[i].name + "/descriptors", type, dims, std::vector<double>(640, 0.5));
    }
  };
  write(dir_ + "/missing.h5", 1, H5T_IEEE_F32LE, true);
  EXPECT_TRUE(fbtest::contains(
      fbtest::error_of([&] { fb::import_hloc_features(db_, dir_ + "/missing.h5"); }),
      "no group for image '" + ims[1].name + "'"));
  write(dir_ + "/int16.h5", 99, H5T_STD_I16LE, true);
  const std::string dtype =
      fbtest::error_of([&] { fb::import_hloc_features(db_, dir_ + "/int16.h5"); });
  EXPECT_TRUE(fbtest::contains(dtype, "image '" + ims[1].name + "': 'descriptors'"));
  EXPECT_TRUE(fbtest::contains(dtype, "int16"));
  write(dir_ + "/untransposed.h5", 99, H5T_IEEE_F32LE, false);
  EXPECT_TRUE(fbtest::contains(
      fbtest::error_of([&] { fb::import_hloc_features(db_, dir_ + "/untransposed.h5"); }),
      "transposed"));
  write(dir_ + "/good.h5", 99, H5T_IEEE_F32LE, true);
  {
    H5Writer w(dir_ + "/bad-matches.h5");
    w.write(ims[0].name + "/sub-" + ims[1].name.substr(4) + "/matches0", H5T_STD_I32LE, {10},
            std::vector<double>(10, 10.0));  // image 1 has keypoints 0..9
  }
  EXPECT_TRUE(fbtest::contains(fbtest::error_of([&] {
                                 fb::import_hloc_features(db_, dir_ + "/good.h5",
                                                          dir_ + "/bad-matches.h5");
                               }),
                               "not -1 or one of the 10 keypoints"));
  fbtest::write_bytes(dir_ + "/not.h5", "not an HDF5 file");
  EXPECT_TRUE(
      fbtest::contains(fbtest::error_of([&] { fb::import_hloc_features(db_, dir_ + "/not.h5"); }),
                       "cannot open HDF5 file"));
  EXPECT_EQ(features_snapshot(db_), before);
}

TEST_F(HlocFiles, CommandLineExportAndImport) {
  match(db_);
  const std::string features = dir_ + "/cli-features.h5";
  const std::string matches = dir_ + "/cli-matches.h5";
  const auto ex = colmap_boost("export --format hloc --database_path " + db_ + " --output_path " +
                               features + " --matches_path " + matches);
  ASSERT_EQ(ex.status, 0) << ex.output;
  EXPECT_TRUE(fbtest::contains(ex.output, "pairs"));
  const std::string target = fresh_target("cli-target.db");
  const auto im = colmap_boost("import --format hloc --database_path " + target + " --input_path " +
                               features + " --matches_path " + matches);
  ASSERT_EQ(im.status, 0) << im.output;
  EXPECT_EQ(all_matches(target), all_matches(db_));
  const auto eth = colmap_boost("export --database_path " + db_ + " --output_path " + dir_ +
                                "/eth --matches_path " + matches);
  EXPECT_NE(eth.status, 0);
  EXPECT_TRUE(fbtest::contains(eth.output, "--format hloc"));
  EXPECT_FALSE(fs::exists(dir_ + "/eth"));
}
