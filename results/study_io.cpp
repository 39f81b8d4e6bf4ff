#include "results/study_io.hpp"

#include <cstring>
#include <limits>
#include <stdexcept>

#include "base/error.hpp"

namespace cvsid::results {

namespace {
const std::string kG = "/study";

// Calls f(first_row, first_index, count) for each run of consecutive row numbers.
template <class F>
void for_runs(std::span<const std::size_t> rows, F&& f) {
  for (std::size_t a = 0; a < rows.size();) {
    std::size_t b = a + 1;
    while (b < rows.size() && rows[b] == rows[b - 1] + 1) ++b;
    f(rows[a], a, b - a);
    a = b;
  }
}
}  // namespace

void create_study(File& f, const StudyLayout& l) {
  const std::size_t P = l.param_names.size(), Q = l.output_names.size(), M = l.M();
  if (P == 0 || Q == 0 || l.samples.size() != M * P) throw std::invalid_argument("create_study: samples must be (M, P), P, Q > 0");
  f.create_group(kG);
  f.write_strings(kG + "/param_names", l.param_names);
  f.write_strings(kG + "/output_names", l.output_names);
  f.write_attr_string(kG, "model", l.model);
  f.write_attr_string(kG, "design", l.design);
  f.write_attr_string(kG, "protocol", l.protocol);
  f.write_attr_int(kG, "N", l.N);
  f.write_attr_int(kG, "r", l.r);
  f.write_attr_int(kG, "levels", l.levels);
  f.write_attr_int(kG, "seed", l.seed);
  f.reserve(8 * ((M + 255) / 256 * 256) * (P + Q + 1) + kMetadataReserve);  // the rows in whole chunks (uncompressed)
  f.create_rows(kG + "/samples", P, DType::Float64);
  f.create_rows(kG + "/outputs", Q, DType::Float64);
  f.create_rows(kG + "/status", 0, DType::Int64);
  if (M > 0) {
    f.write_rows(kG + "/samples", 0, l.samples.data(), M);
    const std::vector<double> nan(M * Q, std::numeric_limits<double>::quiet_NaN());
    f.write_rows(kG + "/outputs", 0, nan.data(), M);
    const std::vector<std::int64_t> not_run(M, static_cast<std::int64_t>(RowStatus::NotRun));
    f.write_rows(kG + "/status", 0, not_run.data(), M);
  }
  f.flush();
}

std::size_t StudyProgress::done() const {
  std::size_t n = 0;
  for (RowStatus s : status) n += computed(s);
  return n;
}

StudyProgress read_study_progress(const File& f, const StudyLayout& l) {
  const std::size_t Q = l.output_names.size(), M = l.M();
  auto differs = [&](const std::string& what) {
    throw InputError(f.path() + ": /study/" + what + " differs from this study's (was the file written by another configuration?)");
  };
  if (!f.exists(kG + "/status")) throw InputError(f.path() + ": no /study/status to resume from");
  if (f.read_strings(kG + "/param_names") != l.param_names) differs("param_names");
  if (f.read_strings(kG + "/output_names") != l.output_names) differs("output_names");
  const Array<double> s = f.read_doubles(kG + "/samples");
  if (s.data.size() != l.samples.size() ||
      (M > 0 && std::memcmp(s.data.data(), l.samples.data(), M * l.param_names.size() * sizeof(double)) != 0))
    differs("samples");
  StudyProgress p;
  p.outputs = f.read_doubles(kG + "/outputs").data;
  for (std::int64_t s : f.read_ints(kG + "/status").data) p.status.push_back(static_cast<RowStatus>(s));
  if (p.outputs.size() != M * Q || p.status.size() != M) differs("outputs or status shape");
  return p;
}

void write_study_rows(File& f, std::span<const std::size_t> rows, std::span<const double> outputs,
                      std::span<const RowStatus> status, std::size_t Q) {
  if (outputs.size() != rows.size() * Q || status.size() != rows.size())
    throw std::invalid_argument("write_study_rows: outputs must be (rows, Q) and status (rows)");
  f.reserve(std::size_t{16} << 10);  // the rows exist since create_study: rewritten in place, only bookkeeping may grow
  for_runs(rows, [&](std::size_t row, std::size_t k, std::size_t n) { f.write_rows(kG + "/outputs", row, &outputs[k * Q], n); });
  f.flush();
  std::vector<std::int64_t> codes;
  for (RowStatus s : status) codes.push_back(static_cast<std::int64_t>(s));
  for_runs(rows, [&](std::size_t row, std::size_t k, std::size_t n) { f.write_rows(kG + "/status", row, &codes[k], n); });
  f.flush();
}

void write_study_analysis(File& f, const StudyAnalysis& a, std::size_t P, std::size_t Q) {
  const std::vector<std::size_t> pq{P, Q};
  std::size_t values = a.age.size() * 3;  // age, sex, and the values below
  for (const auto& [name, v] : a.indices) values += v.size();
  for (const auto& v : a.covariate_values) values += v.size();
  f.reserve(2 * 8 * values + kMetadataReserve);
  for (const auto& [name, values] : a.indices) f.write_doubles(kG + "/" + name, values, pq);
  if (!a.age.empty()) {
    f.write_doubles(kG + "/covariates/age", a.age);
    f.write_strings(kG + "/covariates/sex", a.sex);
    for (std::size_t k = 0; k < a.covariate_params.size(); ++k)
      f.write_doubles(kG + "/covariates/" + a.covariate_params[k], a.covariate_values[k]);
  }
  f.flush();
}

}  // namespace cvsid::results
