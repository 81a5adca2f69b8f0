// Tests of the HDF5 layer (src/io/hdf5_io.cpp).
#include "qshape/io/hdf5_io.hpp"
#include "test_support.hpp"
#include "qshape/kernels/build_info.hpp"
#include "qshape/kernels/kernel_target.hpp"
#include "qshape/core/eigen.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace qshape::h5 {
namespace {

namespace fs = std::filesystem;

using qshape::testing::expect_error;

// A fresh directory per test, removed afterwards.
class Hdf5Test : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = std::string(info->test_suite_name()) + "_" + info->name();
    std::replace(name.begin(), name.end(), '/', '_');  // typed suites are named "Suite/0"
    dir_ = fs::temp_directory_path() / ("qshape_test_hdf5_" + std::to_string(::getpid()) + "_" + name);
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  const fs::path& dir() const { return dir_; }
  fs::path file(const std::string& name) const { return dir_ / name; }

 private:
  fs::path dir_;
};

// Values exercising the edges of each element type.
template <class T>
std::vector<T> edge_values() {
  using L = std::numeric_limits<T>;
  if constexpr (std::is_floating_point_v<T>)
    return {T(0), T(-0.0), T(1.5), L::lowest(), L::max(), L::denorm_min(), L::infinity(), -L::infinity(),
            L::quiet_NaN(), T(-3.25), T(1e-7), T(42)};
  else
    return {T(0), T(1), L::min(), L::max(), T(L::max() / 3), T(7), T(L::max() - 1), T(100), T(2), T(3), T(4), T(5)};
}

// True if the two arrays hold the same bits (NaN == NaN, -0.0 != 0.0).
template <class T>
bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

template <class T>
class Hdf5TypedTest : public Hdf5Test {};
using ElementTypes = ::testing::Types<float, double, std::int32_t, std::int64_t, std::uint8_t, std::uint64_t>;
TYPED_TEST_SUITE(Hdf5TypedTest, ElementTypes);

TYPED_TEST(Hdf5TypedTest, RoundTripsEveryShapeExactly) {
  using T = TypeParam;
  const std::vector<T> values = edge_values<T>();  // 12 values: also a 3 x 4 matrix
  const fs::path path = this->file("types.h5");
  {
    AtomicFileWriter writer(path);
    const Group root = writer.root();
    root.write<T>("one", values);
    root.write<T>("two", values, 3, 4);
    root.write<T>("empty", std::span<const T>());
    root.write<T>("empty_rows", std::span<const T>(), 0, 5);
    root.write<T>("nested/deeper/column", values);
    writer.commit();
  }
  const File file = File::open(path);
  const Group root = file.root();
  EXPECT_TRUE(same_bits(root.read_1d<T>("one"), values));
  const Array2D<T> two = root.read_2d<T>("two");
  EXPECT_EQ(two.rows, 3u);
  EXPECT_EQ(two.cols, 4u);
  EXPECT_TRUE(same_bits(two.values, values));
  EXPECT_TRUE(root.read_1d<T>("empty").empty());
  const Array2D<T> empty_rows = root.read_2d<T>("empty_rows");
  EXPECT_EQ(empty_rows.rows, 0u);
  EXPECT_EQ(empty_rows.cols, 5u);
  EXPECT_TRUE(empty_rows.values.empty());
  EXPECT_TRUE(same_bits(root.read_1d<T>("nested/deeper/column"), values));

  EXPECT_EQ(root.open_dataset("one").shape(), (Shape{12}));
  EXPECT_EQ(root.open_dataset("two").shape(), (Shape{3, 4}));
  EXPECT_EQ(root.open_dataset("empty").shape(), (Shape{0}));
  EXPECT_EQ(root.open_dataset("empty_rows").shape(), (Shape{0, 5}));
  EXPECT_EQ(root.open_dataset("two").dtype(), dtype_name<T>());

  std::vector<T> into(12);
  root.read_into<T>("two", into, {3, 4});
  EXPECT_TRUE(same_bits(into, values));
}

TEST_F(Hdf5Test, ReadChecksDtypeRankAndShape) {
  const fs::path path = file("checks.h5");
  {
    AtomicFileWriter writer(path);
    const Group group = writer.root().create_group("replay");
    group.write<std::int32_t>("actions", std::vector<std::int32_t>{1, 2, 3});
    group.write<float>("obs", std::vector<float>(6, 1.0f), 2, 3);
    writer.commit();
  }
  const Group root = File::open(path).root();
  expect_error<std::runtime_error>([&] { root.read_1d<float>("replay/actions"); },
                                   {"'/replay/actions'", path.string(), "int32", "expected float32"});
  expect_error<std::runtime_error>([&] { root.read_1d<std::int64_t>("replay/actions"); }, {"int32", "int64"});
  expect_error<std::runtime_error>([&] { root.read_2d<std::int32_t>("replay/actions"); },
                                   {"'/replay/actions'", "shape (3,)", "2-D"});
  expect_error<std::runtime_error>([&] { root.read_1d<float>("replay/obs"); }, {"shape (2, 3)", "1-D"});
  std::vector<float> out(8);
  expect_error<std::runtime_error>([&] { root.read_into<float>("replay/obs", out, {2, 4}); },
                                   {"'/replay/obs'", "shape (2, 3)", "expected (2, 4)"});
  expect_error<std::invalid_argument>([&] { root.read_into<float>("replay/obs", out, {2, 3}); },
                                      {"holds 8 values", "needs 6"});
  expect_error<std::runtime_error>([&] { root.read_1d<float>("replay/missing"); }, {"no dataset 'replay/missing'"});
  expect_error<std::runtime_error>([&] { root.read_1d<float>("replay"); }, {"'replay' is a group, not a dataset"});
}

TEST_F(Hdf5Test, WriteRejectsWrongSizeAndExistingNames) {
  AtomicFileWriter writer(file("write.h5"));
  const Group root = writer.root();
  const std::vector<double> values(5);
  expect_error<std::invalid_argument>([&] { root.write<double>("m", values, 2, 3); }, {"'m'", "(2, 3)", "got 5"});
  root.write<double>("m", values);
  expect_error<std::runtime_error>([&] { root.write<double>("m", values); }, {"'m'", "exists"});
}

TEST_F(Hdf5Test, FeaturesByBatchMatrixIsStoredOneRowPerSample) {
  // A column-major features x batch matrix is written as (batch, features), unchanged in memory.
  Eigen::MatrixXf m(3, 4);  // [features x batch]
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index k = 0; k < m.rows(); ++k) m(k, j) = static_cast<float>(10 * j + k);
  const fs::path path = file("matrix.h5");
  {
    AtomicFileWriter writer(path);
    writer.root().write<float>("m", std::span<const float>(m.data(), m.size()), m.cols(), m.rows());
    writer.commit();
  }
  const Array2D<float> stored = File::open(path).root().read_2d<float>("m");
  ASSERT_EQ(stored.rows, 4u);
  ASSERT_EQ(stored.cols, 3u);
  for (std::size_t j = 0; j < 4; ++j)
    for (std::size_t k = 0; k < 3; ++k) EXPECT_EQ(stored.values[j * 3 + k], m(k, j));
}

TEST_F(Hdf5Test, AttributesRoundTrip) {
  const fs::path path = file("attrs.h5");
  const std::vector<std::int64_t> ints{std::numeric_limits<std::int64_t>::min(), -1, 0, 7,
                                       std::numeric_limits<std::int64_t>::max()};
  const std::vector<double> doubles{-0.0, 1e-300, 3.5, std::numeric_limits<double>::infinity()};
  {
    AtomicFileWriter writer(path);
    const Group root = writer.root();
    root.set_attr_string("name", "pendulum \xcf\x80 run");  // UTF-8
    root.set_attr_string("empty", "");
    root.set_attr_int("seed", std::numeric_limits<std::int64_t>::min());
    root.set_attr_double("gamma", 0.99);
    root.set_attr_ints("ints", ints);
    root.set_attr_doubles("doubles", doubles);
    root.set_attr_ints("no_ints", {});
    root.set_attr_int("replaced", 1);
    root.set_attr_string("replaced", "now a string");
    const Dataset dataset = root.write<float>("curve", std::vector<float>{1.0f, 2.0f});
    dataset.set_attr_string("units", "return");
    writer.commit();
  }
  const Group root = File::open(path).root();
  EXPECT_EQ(root.attr_string("name"), "pendulum \xcf\x80 run");
  EXPECT_EQ(root.attr_string("empty"), "");
  EXPECT_EQ(root.attr_int("seed"), std::numeric_limits<std::int64_t>::min());
  EXPECT_EQ(root.attr_double("gamma"), 0.99);
  EXPECT_EQ(root.attr_ints("ints"), ints);
  const std::vector<double> read_doubles = root.attr_doubles("doubles");
  EXPECT_TRUE(same_bits(read_doubles, doubles));
  EXPECT_TRUE(root.attr_ints("no_ints").empty());
  EXPECT_EQ(root.attr_ints("seed"), (std::vector<std::int64_t>{std::numeric_limits<std::int64_t>::min()}));
  EXPECT_EQ(root.attr_string("replaced"), "now a string");
  EXPECT_EQ(root.open_dataset("curve").attr_string("units"), "return");
  EXPECT_TRUE(root.has_attr("seed"));
  EXPECT_FALSE(root.has_attr("missing"));

  expect_error<std::runtime_error>([&] { root.attr_int("missing"); }, {"no attribute 'missing'", path.string()});
  expect_error<std::runtime_error>([&] { root.attr_int("name"); }, {"'name'", "string", "expected an integer"});
  expect_error<std::runtime_error>([&] { root.attr_double("seed"); }, {"'seed'", "int64", "expected a float"});
  expect_error<std::runtime_error>([&] { root.attr_string("gamma"); }, {"'gamma'", "float64", "expected a string"});
  expect_error<std::runtime_error>([&] { root.attr_int("ints"); }, {"'ints'", "5 elements"});
}

// Every file records the build that wrote it; attributes list by name with their types.
TEST_F(Hdf5Test, EveryFileRecordsTheBuildAndListsItsAttributes) {
  const fs::path path = file("provenance.h5");
  {
    AtomicFileWriter writer(path);
    writer.root().set_attr_int("seed", 3);
    writer.root().set_attr_doubles("pair", std::vector<double>{1, 2});
    writer.commit();
  }
  const Group root = File::open(path).root();
  std::vector<std::string> names;
  for (const auto& [name, value] : build_info_fields()) {
    EXPECT_EQ(root.attr_string(name), value) << name;
    EXPECT_FALSE(value.empty()) << name;
    names.push_back(name);
  }
  names.insert(names.end(), {"pair", "seed"});
  std::sort(names.begin(), names.end());
  EXPECT_EQ(root.attr_names(), names);
  EXPECT_EQ(root.attr_type("seed"), (std::pair<std::string, std::size_t>{"int64", 1}));
  EXPECT_EQ(root.attr_type("pair"), (std::pair<std::string, std::size_t>{"float64", 2}));
  EXPECT_EQ(root.attr_type("qshape_version"), (std::pair<std::string, std::size_t>{"string", 1}));
  const BuildInfo& build = build_info();
  EXPECT_EQ(build.version.rfind("0.", 0), 0u) << build.version;
  EXPECT_TRUE(build.kernel_target.ends_with("; dense layers and env steps Highway " + kernels::highway_version() + " " +
                                            kernels::kernel_target()))
      << build.kernel_target;
  EXPECT_EQ(build_info_json().front(), '{');
  EXPECT_NE(build_info_json().find("\"qshape_git_commit\": \"" + build.git_commit + "\""), std::string::npos);
}

TEST_F(Hdf5Test, GroupsNestExistAndList) {
  const fs::path path = file("groups.h5");
  {
    AtomicFileWriter writer(path);
    const Group root = writer.root();
    const Group c = root.create_group("a/b/c");
    c.write<std::uint8_t>("flags", std::vector<std::uint8_t>{1, 0});
    root.create_group("z");
    root.create_group("m").create_group("n");
    expect_error<std::runtime_error>([&] { root.create_group("a/b"); }, {"'a/b'", "exists"});
    writer.commit();
  }
  const Group root = File::open(path).root();
  EXPECT_TRUE(root.exists("a"));
  EXPECT_TRUE(root.exists("a/b/c"));
  EXPECT_TRUE(root.exists("/a/b/c/flags"));
  EXPECT_TRUE(root.exists("m/n"));
  EXPECT_FALSE(root.exists("a/x/c"));
  EXPECT_FALSE(root.exists("a/b/c/flags/deeper"));
  EXPECT_FALSE(root.exists("nothing"));
  EXPECT_FALSE(root.exists(""));
  EXPECT_TRUE(root.is_group("a/b"));
  EXPECT_FALSE(root.is_group("a/b/c/flags"));
  EXPECT_FALSE(root.is_group("nothing"));
  EXPECT_EQ(root.children(), (std::vector<std::string>{"a", "m", "z"}));
  EXPECT_EQ(root.open_group("a/b").children(), (std::vector<std::string>{"c"}));
  EXPECT_EQ(root.open_group("a/b/c").children(), (std::vector<std::string>{"flags"}));
  EXPECT_TRUE(root.open_group("z").children().empty());
  expect_error<std::runtime_error>([&] { root.open_group("a/b/c/flags"); }, {"is a dataset, not a group"});
  expect_error<std::runtime_error>([&] { root.open_group("a/q"); }, {"no group 'a/q'", path.string()});
}

TEST_F(Hdf5Test, AtomicWriterPublishesOnlyOnCommit) {
  const fs::path path = file("run.h5");
  AtomicFileWriter writer(path);
  EXPECT_EQ(writer.temp_path(), fs::path(path.string() + ".tmp." + std::to_string(::getpid())));
  const Group group = writer.root().create_group("run");
  group.write<double>("returns", std::vector<double>{1.0, 2.0});
  EXPECT_TRUE(fs::exists(writer.temp_path()));
  EXPECT_FALSE(fs::exists(path));
  writer.commit();  // `group` is still open: commit closes it too
  EXPECT_TRUE(writer.committed());
  EXPECT_TRUE(fs::exists(path));
  EXPECT_FALSE(fs::exists(writer.temp_path()));
  EXPECT_EQ(File::open(path).root().read_1d<double>("run/returns"), (std::vector<double>{1.0, 2.0}));
  expect_error<std::logic_error>([&] { writer.root(); }, {"already committed"});
  expect_error<std::logic_error>([&] { writer.commit(); }, {"already committed"});
  expect_error<std::runtime_error>([&] { group.set_attr_int("late", 1); }, {});
}

TEST_F(Hdf5Test, AbandonedWriterRemovesTemporaryAndKeepsOldFile) {
  const fs::path path = file("checkpoint.h5");
  {
    AtomicFileWriter writer(path);
    writer.root().set_attr_int("step", 1);
    writer.commit();
  }
  fs::path temp;
  {
    AtomicFileWriter writer(path);
    writer.root().set_attr_int("step", 2);
    temp = writer.temp_path();
    EXPECT_TRUE(fs::exists(temp));
  }  // abandoned, as when an exception unwinds a save
  EXPECT_FALSE(fs::exists(temp));
  EXPECT_EQ(File::open(path).root().attr_int("step"), 1);
  {
    AtomicFileWriter writer(path);
    writer.root().set_attr_int("step", 3);
    AtomicFileWriter moved(std::move(writer));
    moved.commit();
  }
  EXPECT_EQ(File::open(path).root().attr_int("step"), 3);
  EXPECT_EQ(std::distance(fs::directory_iterator(path.parent_path()), fs::directory_iterator()), 1);
}

TEST_F(Hdf5Test, AtomicWriterNeedsAnExistingDirectory) {
  const fs::path path = file("missing_dir/run.h5");
  expect_error<std::runtime_error>([&] { AtomicFileWriter writer(path); },
                                   {path.string(), "directory", "does not exist"});
}

TEST_F(Hdf5Test, IdenticalContentGivesIdenticalBytes) {
  const auto write = [&](const fs::path& path) {
    AtomicFileWriter writer(path);
    const Group group = writer.root().create_group("g");
    group.write<float>("x", std::vector<float>{1.0f, 2.0f, 3.0f});
    group.set_attr_string("s", "v");
    writer.commit();
  };
  write(file("a.h5"));
  sleep(1);  // a modification time, if stored, would now differ
  write(file("b.h5"));
  std::ifstream a(file("a.h5"), std::ios::binary);
  std::ifstream b(file("b.h5"), std::ios::binary);
  const std::string bytes_a{std::istreambuf_iterator<char>(a), {}};
  const std::string bytes_b{std::istreambuf_iterator<char>(b), {}};
  EXPECT_EQ(bytes_a, bytes_b);
}

TEST_F(Hdf5Test, OpenNamesThePathAndTheProblem) {
  expect_error<std::runtime_error>([&] { File::open(file("absent.h5")); },
                                   {file("absent.h5").string(), "No such file"});
  std::ofstream(file("notes.txt")) << "this is not HDF5\n";
  expect_error<std::runtime_error>([&] { File::open(file("notes.txt")); },
                                   {file("notes.txt").string(), "not an HDF5 file"});
  std::ofstream(file("empty.h5")).flush();
  expect_error<std::runtime_error>([&] { File::open(file("empty.h5")); }, {"not an HDF5 file", "0 bytes"});
  expect_error<std::runtime_error>([&] { File::open(dir()); }, {"is a directory"});

  {
    AtomicFileWriter writer(file("whole.h5"));
    writer.root().write<double>("x", std::vector<double>(1000, 1.0));
    writer.commit();
  }
  const auto size = fs::file_size(file("whole.h5"));
  fs::copy_file(file("whole.h5"), file("truncated.h5"));
  fs::resize_file(file("truncated.h5"), size / 2);
  expect_error<std::runtime_error>([&] { File::open(file("truncated.h5")); },
                                   {file("truncated.h5").string(), "truncated or corrupt", "HDF5: truncated file"});
}

TEST_F(Hdf5Test, FormatCheckNamesForeignAndVersionMismatches) {
  const fs::path path = file("format.h5");
  {
    AtomicFileWriter writer(path);
    const Group root = writer.root();
    write_format(root.create_group("replay"), "qshape-replay", 2);
    root.create_group("foreign");
    writer.commit();
  }
  const Group root = File::open(path).root();
  const Group replay = root.open_group("replay");
  EXPECT_EQ(check_format(replay, "qshape-replay", 1, 3), 2);
  EXPECT_EQ(replay.attr_string("qshape_format"), "qshape-replay");
  EXPECT_EQ(replay.attr_int("qshape_format_version"), 2);
  expect_error<std::runtime_error>([&] { check_format(replay, "qshape-results", 1, 1); },
                                   {"'/replay'", "holds 'qshape-replay' data, expected 'qshape-results'"});
  expect_error<std::runtime_error>([&] { check_format(replay, "qshape-replay", 1, 1); },
                                   {"version 2", "newer", "version 1"});
  expect_error<std::runtime_error>([&] { check_format(replay, "qshape-replay", 3, 4); },
                                   {"version 2", "older", "versions 3 to 4"});
  expect_error<std::runtime_error>([&] { check_format(root.open_group("foreign"), "qshape-replay", 1, 1); },
                                   {"'/foreign'", "no qshape_format attribute"});
}

using qshape::testing::python_with_h5py;

TEST_F(Hdf5Test, H5pyReadsWhatWeWrite) {
  const std::string python = python_with_h5py();
  if (python.empty()) GTEST_SKIP() << "python3 with h5py and numpy not found";
  const fs::path path = file("for_h5py.h5");
  {
    AtomicFileWriter writer(path);
    const Group root = writer.root();
    write_format(root, "qshape-test", 1);
    const Group run = root.create_group("runs/seed_0");
    run.write<float>("f32", std::vector<float>{1.5f, -2.0f});
    run.write<double>("f64", std::vector<double>{0.1, 0.2, 0.3, 0.4, 0.5, 0.6}, 2, 3);
    run.write<std::int32_t>("i32", std::vector<std::int32_t>{-7, 7});
    run.write<std::int64_t>("i64", std::vector<std::int64_t>{std::numeric_limits<std::int64_t>::min()});
    run.write<std::uint8_t>("u8", std::vector<std::uint8_t>{0, 1, 255});
    run.write<std::uint64_t>("u64", std::vector<std::uint64_t>{std::numeric_limits<std::uint64_t>::max()});
    run.write<float>("empty", std::span<const float>(), 0, 4);
    run.set_attr_string("status", "done");
    run.set_attr_int("seed", 12345);
    run.set_attr_double("gamma", 0.99);
    run.set_attr_ints("hidden", std::vector<std::int64_t>{64, 64});
    run.set_attr_doubles("range", std::vector<double>{-2.0, 2.0});
    writer.commit();
  }
  const std::string script =
      "import sys, h5py, numpy as np\n"
      "f = h5py.File(sys.argv[1], \"r\")\n"
      "assert f.attrs[\"qshape_format\"] == \"qshape-test\" and isinstance(f.attrs[\"qshape_format\"], str)\n"
      "assert f.attrs[\"qshape_format_version\"] == 1\n"
      "r = f[\"runs/seed_0\"]\n"
      "assert r[\"f32\"].dtype == np.float32 and list(r[\"f32\"][()]) == [1.5, -2.0]\n"
      "assert r[\"f64\"].shape == (2, 3) and r[\"f64\"][1, 0] == 0.4 and r[\"f64\"][0, 2] == 0.3\n"
      "assert r[\"i32\"].dtype == np.int32 and list(r[\"i32\"][()]) == [-7, 7]\n"
      "assert r[\"i64\"].dtype == np.int64 and r[\"i64\"][0] == -2**63\n"
      "assert r[\"u8\"].dtype == np.uint8 and list(r[\"u8\"][()]) == [0, 1, 255]\n"
      "assert r[\"u64\"].dtype == np.uint64 and int(r[\"u64\"][0]) == 2**64 - 1\n"
      "assert r[\"empty\"].shape == (0, 4) and r[\"empty\"][()].size == 0\n"
      "assert r.attrs[\"status\"] == \"done\" and isinstance(r.attrs[\"status\"], str)\n"
      "assert r.attrs[\"seed\"] == 12345 and r.attrs[\"gamma\"] == 0.99\n"
      "assert list(r.attrs[\"hidden\"]) == [64, 64] and list(r.attrs[\"range\"]) == [-2.0, 2.0]\n"
      "assert sorted(f[\"runs\"].keys()) == [\"seed_0\"]\n";
  const std::string command = python + " -c '" + script + "' '" + path.string() + "'";
  EXPECT_EQ(std::system(command.c_str()), 0) << "h5py check failed: " << command;
}

}  // namespace
}  // namespace qshape::h5
