// Helpers every test executable may share: the message of an expected InputError, a file's
// bytes, and a run of the cvsid executable (CVSID_EXE) with its stderr captured.
#pragma once
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>

#include "base/error.hpp"

namespace test_util {

// Message of the InputError f() throws; fails the test if it throws nothing or something else.
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const cvsid::InputError& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected cvsid::InputError, got: " << e.what();
    return {};
  }
  ADD_FAILURE() << "expected cvsid::InputError, nothing thrown";
  return {};
}

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

struct CliRun {
  int status;       // exit status, -1 if killed by a signal
  std::string err;  // stderr
};
// `<prefix> cvsid <args>` (prefix: e.g. an mpirun command line) with stderr captured in `dir`.
// The stderr file is per process and call: ctest runs tests in parallel processes.
inline CliRun run_cvsid(const std::string& args, const std::filesystem::path& dir, const std::string& prefix = "") {
  static int calls = 0;
  std::filesystem::create_directories(dir);
  const std::filesystem::path err = dir / ("stderr_" + std::to_string(getpid()) + "_" + std::to_string(++calls) + ".txt");
  const std::string cmd = prefix + " '" + CVSID_EXE + "' " + args + " >/dev/null 2>'" + err.string() + "'";
  const int w = std::system(cmd.c_str());
  return {WIFEXITED(w) ? WEXITSTATUS(w) : -1, slurp(err)};
}

}  // namespace test_util
