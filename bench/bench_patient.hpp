// The patient and free parameters a model-D benchmark runs on (--cohort, --patient, --free):
// loaded and checked once for every plain-main benchmark that takes them.
#pragma once
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "core/models/closed_loop.hpp"
#include "data/cohort.hpp"

namespace cvsid::bench {

struct BenchPatient {
  data::Patient patient;
  data::PatientData data;
  std::vector<int> sens;  // indices of the --free parameters in model D's table
};

// nullopt (the reason on stderr) when the patient index is out of range or a name is unknown.
inline std::optional<BenchPatient> load_bench_patient(const std::string& cohort, int patient, const std::string& free) {
  const auto c = data::read_cohort(cohort);
  if (patient < 0 || patient >= static_cast<int>(c.patients.size())) {
    std::fprintf(stderr, "--patient %d: the cohort has %zu patients\n", patient, c.patients.size());
    return std::nullopt;
  }
  BenchPatient b{c.patients[patient], data::load_patient(c.patients[patient], c.source), {}};
  for (const auto& n : split_list(free)) {
    const int k = find_param(models::ClosedLoop::params(), n);
    if (k < 0) {
      std::fprintf(stderr, "--free: unknown parameter %s\n", n.c_str());
      return std::nullopt;
    }
    b.sens.push_back(k);
  }
  return b;
}

}  // namespace cvsid::bench
