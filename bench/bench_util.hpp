// Small helpers the plain-main benchmarks share: this process's CPU time and comma-separated
// option lists ("1e-4,1e-6" -> {1e-4, 1e-6}; empty items are skipped; std::stod throws on a
// non-number).
#pragma once
#include <time.h>

#include <sstream>
#include <string>
#include <vector>

namespace cvsid::bench {

// CPU seconds of this process (all threads): steadier than wall time on a shared machine.
inline double cpu_now() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

inline std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> v;
  std::stringstream ss(s);
  for (std::string x; std::getline(ss, x, ',');)
    if (!x.empty()) v.push_back(x);
  return v;
}

inline std::vector<double> number_list(const std::string& s) {
  std::vector<double> v;
  for (const auto& x : split_list(s)) v.push_back(std::stod(x));
  return v;
}

}  // namespace cvsid::bench
