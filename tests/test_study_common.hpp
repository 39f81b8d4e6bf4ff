// Helpers shared by the study tests (test_studies.cpp, test_study_mpi.cpp): run the cvsid
// executable (CVSID_EXE) and compare the /study groups of two results files bit for bit.
#pragma once
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "results/h5file.hpp"
#include "tests/test_util.hpp"

namespace study_test {

namespace fs = std::filesystem;

inline fs::path out_dir() {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_out/studies";
  fs::create_directories(d);
  return d;
}

using test_util::CliRun;
using test_util::slurp;

inline fs::path write(const std::string& name, const std::string& text) {
  const fs::path p = out_dir() / name;
  std::ofstream(p) << text;
  return p;
}

// `<prefix> cvsid <args>` with stderr captured (prefix: e.g. an mpirun command line).
inline CliRun run_cvsid(const std::string& args, const std::string& prefix = "") {
  return test_util::run_cvsid(args, out_dir(), prefix);
}

// Every dataset below /study (recursively) of a and b is equal: same shape, same bytes.
inline void expect_same_study(const std::string& a, const std::string& b) {
  using cvsid::results::File;
  using cvsid::results::Mode;
  const File fa = File::open(a, Mode::ReadOnly), fb = File::open(b, Mode::ReadOnly);
  std::vector<std::string> pending{"/study"}, seen;
  while (!pending.empty()) {
    const std::string g = pending.back();
    pending.pop_back();
    const auto names = fa.list(g);
    EXPECT_EQ(names, fb.list(g)) << g;
    for (const auto& n : names) {
      const std::string p = g + "/" + n;
      if (n == "sobol" || n == "morris" || n == "covariates") {
        pending.push_back(p);
        continue;
      }
      seen.push_back(p);
      if (n == "param_names" || n == "output_names" || n == "sex") {
        EXPECT_EQ(fa.read_strings(p), fb.read_strings(p)) << p;
      } else if (n == "status") {
        EXPECT_EQ(fa.read_ints(p).data, fb.read_ints(p).data) << p;
      } else {
        const auto x = fa.read_doubles(p), y = fb.read_doubles(p);
        ASSERT_EQ(x.dims, y.dims) << p;
        EXPECT_EQ(std::memcmp(x.data.data(), y.data.data(), x.data.size() * sizeof(double)), 0) << p << " differs bitwise";
      }
    }
  }
  EXPECT_GE(seen.size(), 5u) << "too few /study datasets compared";
}

}  // namespace study_test
