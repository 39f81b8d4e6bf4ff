// Runs of `cvsid` in one process and on two MPI ranks, and the check that their files hold the
// same numbers bit for bit (the population fit's promise: fitting/README.md "Processes").
// Only for test targets built with CVSID_MPIEXEC (the mpirun of the MPI build).
#pragma once
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <initializer_list>
#include <string>

#include "results/h5file.hpp"
#include "test_util.hpp"

namespace test_util {

// `cvsid --threads 2 <args> 'dir/one.h5'` and `mpirun -np 2 cvsid --threads 1 <args> 'dir/two.h5'`
// (`args` ends with --out); false (with the failure reported) if either run fails.
inline bool run_one_and_two_ranks(const std::string& args, const std::filesystem::path& dir) {
  const auto r1 = run_cvsid("--threads 2 " + args + "'" + (dir / "one.h5").string() + "'", dir);
  EXPECT_EQ(r1.status, 0) << r1.err;
  const auto r2 = run_cvsid("--threads 1 " + args + "'" + (dir / "two.h5").string() + "'", dir,
                            std::string("'") + CVSID_MPIEXEC + "' --allow-run-as-root --oversubscribe -np 2");
  EXPECT_EQ(r2.status, 0) << r2.err;
  return r1.status == 0 && r2.status == 0;
}

// The float64 datasets `paths` of a and b: same sizes, not empty, same bytes.
inline void expect_same_doubles(const cvsid::results::File& a, const cvsid::results::File& b,
                                std::initializer_list<std::string> paths) {
  for (const std::string& p : paths) {
    const auto x = a.read_doubles(p).data, y = b.read_doubles(p).data;
    ASSERT_EQ(x.size(), y.size()) << p;
    ASSERT_FALSE(x.empty()) << p;
    EXPECT_EQ(std::memcmp(x.data(), y.data(), x.size() * sizeof(double)), 0) << p;
  }
}

}  // namespace test_util
