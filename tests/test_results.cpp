// Write-then-read round trips of cvsid::results::File (results/h5file.hpp), its errors, and the
// crash-safety contract of incremental row datasets. Files go to <build>/test_out/results/.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <regex>
#include <stdexcept>
#include <string>
#include <vector>

#include "base/error.hpp"
#include "results/h5file.hpp"
#include "results/schema.hpp"

namespace {

using cvsid::InputError;
using cvsid::results::DType;
using cvsid::results::File;
using cvsid::results::Mode;
using cvsid::results::RootInfo;

std::string out(const std::string& name) {
  const std::filesystem::path dir = std::filesystem::path(CVSID_BINARY_DIR) / "test_out/results";
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}

RootInfo info() { return {"0.1.0-test", "cvsid fit --cohort p.csv --out f.h5", "[fit]\nsite = \"ao\"\n", ""}; }

// Expects `f` to throw E with a message containing every one of `parts`.
template <class E, class F>
void expect_throw_with(F f, std::initializer_list<std::string> parts) {
  try {
    f();
    ADD_FAILURE() << "no exception thrown";
  } catch (const E& e) {
    for (const std::string& p : parts)
      EXPECT_NE(std::string(e.what()).find(p), std::string::npos)
          << "message '" << e.what() << "' lacks '" << p << "'";
  }
}

TEST(Results, RootInfoAndSchemaAttributes) {
  const std::string path = out("root.h5");
  File::create(path, info()).close();
  File f = File::open(path, Mode::ReadOnly);
  EXPECT_FALSE(f.writable());
  EXPECT_EQ(f.read_attr_string("/", "schema"), "cvsid-results");
  EXPECT_EQ(f.read_attr_int("/", "schema_version"), 1);
  const RootInfo r = f.read_root_info();
  EXPECT_EQ(r.engine_version, "0.1.0-test");
  EXPECT_EQ(r.command_line, "cvsid fit --cohort p.csv --out f.h5");
  EXPECT_EQ(r.config, "[fit]\nsite = \"ao\"\n");
  EXPECT_TRUE(std::regex_match(r.created_utc,
                               std::regex(R"(20\d\d-[01]\d-[0-3]\dT[0-2]\d:[0-5]\d:[0-6]\dZ)")))
      << r.created_utc;
  EXPECT_TRUE(f.list("/").empty());  // attributes are not children
}

TEST(Results, DoublesRoundTrip2DAnd3D) {
  const std::string path = out("doubles.h5");
  std::vector<double> a(3 * 4), b(2 * 3 * 5);
  for (std::size_t i = 0; i < a.size(); ++i) a[i] = 0.25 * static_cast<double>(i) - 1.0;
  for (std::size_t i = 0; i < b.size(); ++i) b[i] = std::exp(0.1 * static_cast<double>(i));
  a[5] = std::numeric_limits<double>::quiet_NaN();
  a[6] = -std::numeric_limits<double>::infinity();
  {
    File f = File::create(path, info());
    f.write_doubles("/fit/estimate", a, {3, 4});
    f.write_doubles("fit/covariance", b, {2, 3, 5});  // relative path = from the root
    f.write_doubles("/simulation/time_s", {0.0, 0.5, 1.0});
  }
  File f = File::open(path, Mode::ReadOnly);
  const auto ra = f.read_doubles("/fit/estimate");
  EXPECT_EQ(ra.dims, (std::vector<std::size_t>{3, 4}));
  ASSERT_EQ(ra.data.size(), a.size());
  for (std::size_t i = 0; i < a.size(); ++i)
    if (i == 5) EXPECT_TRUE(std::isnan(ra.data[i]));
    else EXPECT_EQ(ra.data[i], a[i]) << i;  // bit-exact: float64 on disk
  const auto rb = f.read_doubles("/fit/covariance");
  EXPECT_EQ(rb.dims, (std::vector<std::size_t>{2, 3, 5}));
  EXPECT_EQ(rb.data, b);
  EXPECT_EQ(f.read_doubles("/simulation/time_s").data, (std::vector<double>{0.0, 0.5, 1.0}));
  EXPECT_EQ(f.shape("/fit/covariance"), (std::vector<std::size_t>{2, 3, 5}));
}

TEST(Results, LargeDatasetIsCompressed) {
  const std::string path = out("large.h5");
  std::vector<double> x(1'000'000);  // 8 MB raw, smooth and repetitive
  for (std::size_t i = 0; i < x.size(); ++i) x[i] = static_cast<double>(i % 1000);
  {
    File f = File::create(path, info());
    f.write_doubles("/simulation/states", x, {250'000, 4});
  }
  EXPECT_LT(std::filesystem::file_size(path), x.size() * sizeof(double) / 4);
  const auto r = File::open(path, Mode::ReadOnly).read_doubles("/simulation/states");
  EXPECT_EQ(r.dims, (std::vector<std::size_t>{250'000, 4}));
  EXPECT_EQ(r.data, x);
}

TEST(Results, IntsRoundTrip) {
  const std::string path = out("ints.h5");
  const std::vector<std::int64_t> v{0, 1, -2, 3, std::numeric_limits<std::int64_t>::max(),
                                    std::numeric_limits<std::int64_t>::min()};
  {
    File f = File::create(path, info());
    f.write_ints("/fit/status", v);
    f.write_ints("/study/grid_index", v, {2, 3});
  }
  File f = File::open(path, Mode::ReadOnly);
  const auto r = f.read_ints("/fit/status");
  EXPECT_EQ(r.dims, (std::vector<std::size_t>{6}));
  EXPECT_EQ(r.data, v);
  EXPECT_EQ(f.read_ints("/study/grid_index").dims, (std::vector<std::size_t>{2, 3}));
  const auto asd = f.read_doubles("/fit/status");  // integers read as doubles on request
  EXPECT_EQ(asd.data[2], -2.0);
  EXPECT_EQ(asd.data[3], 3.0);
}

TEST(Results, StringsRoundTripIncludingEmptyAndNonAscii) {
  const std::string path = out("strings.h5");
  const std::vector<std::string> s{"P00100", "", "Ωmega α→β", "Müller", std::string(5000, 'x'),
                                   "nonfinite state at t=1.25 s"};
  {
    File f = File::create(path, info());
    f.write_strings("/fit/patient_id", s);
  }
  File f = File::open(path, Mode::ReadOnly);
  EXPECT_EQ(f.read_strings("/fit/patient_id"), s);
  EXPECT_EQ(f.shape("/fit/patient_id"), (std::vector<std::size_t>{6}));
}

TEST(Results, AttributesOnGroupsAndDatasets) {
  const std::string path = out("attrs.h5");
  {
    File f = File::create(path, info());
    f.write_doubles("/simulation/time_s", {0.0, 1.0});
    f.write_attr_string("/simulation/time_s", "units", "s");
    f.write_attr_double("/simulation", "dt_s", 1e-3);
    f.write_attr_int("/simulation", "beats", 42);
    f.write_attr_string("/simulation", "model", "open-loop");
    f.write_attr_string("/simulation", "model", "closed-loop Ω");  // replaces
    f.write_attr_string("/simulation", "empty", "");
  }
  File f = File::open(path, Mode::ReadWrite);
  EXPECT_EQ(f.read_attr_string("/simulation/time_s", "units"), "s");
  EXPECT_EQ(f.read_attr_double("/simulation", "dt_s"), 1e-3);
  EXPECT_EQ(f.read_attr_int("/simulation", "beats"), 42);
  EXPECT_EQ(f.read_attr_double("/simulation", "beats"), 42.0);
  EXPECT_EQ(f.read_attr_string("/simulation", "model"), "closed-loop Ω");
  EXPECT_EQ(f.read_attr_string("/simulation", "empty"), "");
  EXPECT_TRUE(f.has_attr("/simulation", "beats"));
  EXPECT_FALSE(f.has_attr("/simulation", "nope"));
  EXPECT_FALSE(f.has_attr("/nowhere", "beats"));
  expect_throw_with<InputError>([&] { f.read_attr_int("/simulation", "model"); },
                                {"model", "/simulation", "integer"});
  expect_throw_with<InputError>([&] { f.read_attr_double("/simulation", "nope"); },
                                {path, "attribute 'nope'", "/simulation", "not found"});
}

TEST(Results, ZeroSizeDatasets) {
  const std::string path = out("zero.h5");
  {
    File f = File::create(path, info());
    f.write_doubles("/fit/estimate", {}, {0, 4});
    f.write_doubles("/fit/cost", {});
    f.write_ints("/fit/status", {});
    f.write_strings("/fit/patient_id", {});
    f.create_rows("/study/outputs", 3, DType::Float64);
  }
  File f = File::open(path, Mode::ReadOnly);
  const auto e = f.read_doubles("/fit/estimate");
  EXPECT_EQ(e.dims, (std::vector<std::size_t>{0, 4}));
  EXPECT_TRUE(e.data.empty());
  EXPECT_EQ(f.read_doubles("/fit/cost").dims, (std::vector<std::size_t>{0}));
  EXPECT_TRUE(f.read_ints("/fit/status").data.empty());
  EXPECT_TRUE(f.read_strings("/fit/patient_id").empty());
  EXPECT_EQ(f.shape("/fit/patient_id"), (std::vector<std::size_t>{0}));
  EXPECT_EQ(f.shape("/study/outputs"), (std::vector<std::size_t>{0, 3}));
}

TEST(Results, ExistsListAndIntermediateGroups) {
  const std::string path = out("groups.h5");
  File f = File::create(path, info());
  f.write_doubles("/fit/traces/P00101/time_s", {0.0, 0.8});
  f.write_doubles("/fit/traces/P00100/time_s", {0.0, 0.9});
  f.write_doubles("/fit/traces/P00100/sbp_model", {120.0, 121.5});
  f.create_group("/tune/optimum");
  f.create_group("/tune/optimum");  // idempotent
  EXPECT_TRUE(f.exists("/"));
  EXPECT_TRUE(f.exists("/fit"));
  EXPECT_TRUE(f.exists("/fit/traces/P00100/sbp_model"));
  EXPECT_TRUE(f.exists("/tune/optimum"));
  EXPECT_FALSE(f.exists("/fit/traces/P99999"));
  EXPECT_FALSE(f.exists("/nothing/deeper/still"));
  EXPECT_FALSE(f.exists("/fit/traces/P00100/time_s/below_a_dataset"));
  EXPECT_EQ(f.list("/"), (std::vector<std::string>{"fit", "tune"}));
  EXPECT_EQ(f.list("/fit/traces"), (std::vector<std::string>{"P00100", "P00101"}));
  EXPECT_EQ(f.list("/fit/traces/P00100"), (std::vector<std::string>{"sbp_model", "time_s"}));
  EXPECT_TRUE(f.list("/tune/optimum").empty());
  expect_throw_with<InputError>([&] { f.list("/fit/nope"); }, {"/fit/nope", "not found"});
  EXPECT_EQ(f.read_doubles("/fit/traces/P00100/sbp_model").data,
            (std::vector<double>{120.0, 121.5}));
}

TEST(Results, ReplacingADatasetChangesShapeAndType) {
  const std::string path = out("replace.h5");
  File f = File::create(path, info());
  f.write_doubles("/study/outputs", {1, 2, 3, 4, 5, 6}, {2, 3});
  f.write_ints("/study/outputs", {7, 8});
  const auto r = f.read_ints("/study/outputs");
  EXPECT_EQ(r.dims, (std::vector<std::size_t>{2}));
  EXPECT_EQ(r.data, (std::vector<std::int64_t>{7, 8}));
}

TEST(Results, IncrementalRowsAcrossReopen) {
  const std::string path = out("rows.h5");
  constexpr std::size_t kCols = 3;
  auto rows = [](std::size_t first, std::size_t n) {
    std::vector<double> v(n * kCols);
    for (std::size_t r = 0; r < n; ++r)
      for (std::size_t c = 0; c < kCols; ++c) v[r * kCols + c] = 100.0 * (first + r) + c;
    return v;
  };
  {
    File f = File::create(path, info());
    f.create_rows("/study/outputs", kCols, DType::Float64, 4);
    f.create_rows("/study/status", 0, DType::Int64, 4);
    const auto a = rows(0, 10);
    f.write_rows("/study/outputs", 0, a.data(), 10);
    const std::vector<std::int64_t> st{0, 1, 0, 2, 0, 0, 3, 0, 0, 0};
    f.write_rows("/study/status", 0, st.data(), st.size());
    f.close();
    EXPECT_FALSE(f.is_open());
  }
  {
    File f = File::open(path, Mode::ReadWrite);
    EXPECT_EQ(f.shape("/study/outputs"), (std::vector<std::size_t>{10, kCols}));
    const auto b = rows(10, 7);
    f.write_rows("/study/outputs", 10, b.data(), 7);
    const auto c = rows(20, 2);  // past the end: rows 17..19 stay at the fill value 0
    f.write_rows("/study/outputs", 20, c.data(), 2);
    const auto fix = rows(3, 1);  // overwrite inside the extent
    f.write_rows("/study/outputs", 3, fix.data(), 1);
    const std::vector<std::int64_t> st{1, 1};
    f.write_rows("/study/status", 10, st.data(), 2);
    f.write_rows("/study/outputs", 5, static_cast<const double*>(nullptr), 0);  // no-op
  }
  File f = File::open(path, Mode::ReadOnly);
  const auto r = f.read_doubles("/study/outputs");
  ASSERT_EQ(r.dims, (std::vector<std::size_t>{22, kCols}));
  for (std::size_t i = 0; i < 22; ++i)
    for (std::size_t c = 0; c < kCols; ++c) {
      const double want = (i >= 17 && i < 20) ? 0.0 : 100.0 * i + c;
      EXPECT_EQ(r.data[i * kCols + c], want) << "row " << i << " col " << c;
    }
  const auto s = f.read_ints("/study/status");
  EXPECT_EQ(s.dims, (std::vector<std::size_t>{12}));
  EXPECT_EQ(s.data, (std::vector<std::int64_t>{0, 1, 0, 2, 0, 0, 3, 0, 0, 0, 1, 1}));
}

// A child process writes rows, flushes after the first kFlushed rows (mid-chunk, so the partly
// filled chunk is rewritten later), writes many more rows (past the 1 MiB chunk cache, so HDF5
// evicts chunks after the flush) and SIGKILLs itself without closing. The flushed rows must be
// readable. HDF5 1.10 without SWMR makes no formal promise; File makes it hold by never reusing
// freed space and keeping row chunks uncompressed (with deflate this test failed every time:
// "inflate() failed" on the rewritten chunk). Verified with --gtest_repeat=300 and a separate
// randomized stress of 600 kills (chunk size, batch size, flush interval, 1-8 columns).
TEST(Results, FlushedRowsSurviveSigkill) {
  const std::string path = out("killed.h5");
  constexpr std::size_t kCols = 4, kFlushed = 1000, kMore = 60000, kBatch = 500;
  auto value = [](std::size_t r, std::size_t c) { return 0.5 * r + 1000.0 * c; };
  std::filesystem::remove(path);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {  // child: never returns into GoogleTest
    try {
      File f = File::create(path, info());
      f.create_rows("/study/outputs", kCols, DType::Float64, 64);
      std::vector<double> v(kBatch * kCols);
      for (std::size_t first = 0; first < kFlushed + kMore; first += kBatch) {
        for (std::size_t r = 0; r < kBatch; ++r)
          for (std::size_t c = 0; c < kCols; ++c) v[r * kCols + c] = value(first + r, c);
        f.write_rows("/study/outputs", first, v.data(), kBatch);
        if (first + kBatch == kFlushed) f.flush();
      }
      raise(SIGKILL);
    } catch (...) {
    }
    _exit(3);
  }
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status)) << "child exited with " << WEXITSTATUS(status);
  EXPECT_EQ(WTERMSIG(status), SIGKILL);
  File f = File::open(path, Mode::ReadOnly);
  const auto r = f.read_doubles("/study/outputs");
  ASSERT_EQ(r.dims.size(), 2u);
  EXPECT_EQ(r.dims[1], kCols);
  ASSERT_GE(r.dims[0], kFlushed);
  for (std::size_t i = 0; i < kFlushed; ++i)
    for (std::size_t c = 0; c < kCols; ++c)
      ASSERT_EQ(r.data[i * kCols + c], value(i, c)) << "row " << i << " col " << c;
  EXPECT_EQ(f.read_root_info().engine_version, "0.1.0-test");
}

TEST(Results, MoveTransfersOwnership) {
  const std::string path = out("move.h5");
  File a = File::create(path, info());
  File b = std::move(a);
  EXPECT_FALSE(a.is_open());  // NOLINT(bugprone-use-after-move): the contract under test
  EXPECT_TRUE(b.is_open());
  b.write_ints("/x", {5});
  File c = File::create(out("move2.h5"), info());
  c = std::move(b);  // closes move2.h5, takes move.h5
  EXPECT_EQ(c.path(), path);
  EXPECT_EQ(c.read_ints("/x").data, (std::vector<std::int64_t>{5}));
  expect_throw_with<std::logic_error>([&] { b.read_ints("/x"); }, {"closed"});
}

TEST(Results, ErrorOpenMissingFileNamesPath) {
  const std::string path = out("does_not_exist.h5");
  std::filesystem::remove(path);
  expect_throw_with<InputError>([&] { File::open(path, Mode::ReadOnly); }, {path, "no such file"});
}

TEST(Results, ErrorOpenNonHdf5FileNamesPath) {
  const std::string path = out("not_hdf5.h5");
  std::ofstream(path) << "time_s,sbp_mmHg\n0,120\n";
  expect_throw_with<InputError>([&] { File::open(path, Mode::ReadOnly); },
                                {path, "not an HDF5 file"});
}

TEST(Results, ErrorSchemaMismatch) {
  const std::string path = out("other_schema.h5");
  File::create(path, info()).write_attr_string("/", "schema", "someone-else");
  expect_throw_with<InputError>([&] { File::open(path, Mode::ReadOnly); },
                                {path, "someone-else", "cvsid-results"});
  const std::string path2 = out("future_schema.h5");
  File::create(path2, info()).write_attr_int("/", "schema_version", 2);
  expect_throw_with<InputError>([&] { File::open(path2, Mode::ReadOnly); },
                                {path2, "schema_version 2"});
}

TEST(Results, ErrorCreateInMissingDirectory) {
  const std::string path = out("no_such_dir/sub/out.h5");
  expect_throw_with<InputError>([&] { File::create(path, info()); },
                                {path, "cannot create", "No such file or directory"});
}

TEST(Results, ErrorMissingDatasetAndWrongType) {
  const std::string path = out("errors.h5");
  File f = File::create(path, info());
  f.write_doubles("/fit/cost", {1.5});
  f.write_strings("/fit/patient_id", {"P1"});
  expect_throw_with<InputError>([&] { f.read_doubles("/fit/estimate"); },
                                {path, "/fit/estimate", "not found"});
  expect_throw_with<InputError>([&] { f.read_doubles("/nope/estimate"); }, {"/nope/estimate"});
  expect_throw_with<InputError>([&] { f.read_ints("/fit/cost"); }, {"/fit/cost", "integers"});
  expect_throw_with<InputError>([&] { f.read_doubles("/fit/patient_id"); },
                                {"/fit/patient_id", "numbers"});
  expect_throw_with<InputError>([&] { f.read_strings("/fit/cost"); }, {"/fit/cost", "strings"});
  expect_throw_with<std::invalid_argument>([&] { f.write_doubles("/fit/x", {1, 2, 3}, {2, 2}); },
                                           {"/fit/x", "4 elements", "3"});
  expect_throw_with<std::invalid_argument>(
      [&] { f.write_strings("/fit/s", {std::string("a\0b", 3)}); }, {"/fit/s", "NUL"});
  // An HDF5 failure is a LibraryError naming the call, file and object: a dataset below a
  // dataset cannot be created.
  expect_throw_with<cvsid::LibraryError>([&] { f.write_doubles("/fit/cost/inner", {1.0}); },
                                         {"H5Dcreate2", path, "/fit/cost/inner"});
  EXPECT_EQ(f.read_doubles("/fit/cost").data, (std::vector<double>{1.5}));  // still usable
}

TEST(Results, ErrorReadOnlyFileRejectsWrites) {
  const std::string path = out("readonly.h5");
  File::create(path, info()).close();
  File f = File::open(path, Mode::ReadOnly);
  expect_throw_with<std::logic_error>([&] { f.write_ints("/x", {1}); }, {path, "read-only"});
  EXPECT_FALSE(f.exists("/x"));
}

// Interoperability: the file reads as documented in docs/schema.md with Debian's h5py.
TEST(Results, ReadableWithH5py) {
  if (std::system("/usr/bin/python3 -c 'import h5py' >/dev/null 2>&1") != 0)
    FAIL() << "/usr/bin/python3 with h5py not available (scripts/setup installs python3-h5py)";
  const std::string path = out("h5py.h5");
  {
    File f = File::create(path, info());
    f.write_strings("/fit/param_names", {"K1", "T1", "Ω"});
    f.write_doubles("/fit/estimate", {1, 2, 3, 4, 5, 6}, {2, 3});
    f.write_ints("/fit/status", {0, 2});
    f.create_rows("/study/outputs", 2, DType::Float64, 8);
    const double rows[] = {1.5, 2.5};
    f.write_rows("/study/outputs", 0, rows, 1);
  }
  const std::string script = out("h5py_check.py");
  std::ofstream(script) << R"(import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
assert f.attrs["schema"] == "cvsid-results", f.attrs["schema"]
assert int(f.attrs["schema_version"]) == 1
assert f.attrs["engine_version"] == "0.1.0-test"
assert list(f["fit/param_names"].asstr()[()]) == ["K1", "T1", "\u03a9"]
assert f["fit/estimate"].shape == (2, 3) and f["fit/estimate"][1, 2] == 6.0
assert f["fit/estimate"].compression == "gzip" and f["fit/estimate"].compression_opts == 4
assert list(f["fit/status"][()]) == [0, 2] and f["fit/status"].dtype == np.int64
assert f["study/outputs"].maxshape == (None, 2) and f["study/outputs"][0, 1] == 2.5
assert f["study/outputs"].compression is None  # row datasets: uncompressed for crash safety
)";
  EXPECT_EQ(std::system(("/usr/bin/python3 " + script + " " + path).c_str()), 0);
}

}  // namespace
