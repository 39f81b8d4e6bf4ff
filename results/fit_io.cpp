#include "results/fit_io.hpp"

#include <cmath>
#include <filesystem>
#include <limits>
#include <stdexcept>
#include <system_error>

#include "base/error.hpp"

namespace cvsid::results {

namespace {
const std::string kG = "/fit";
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kChi2_95 = 3.841458820694124;  // 95% quantile of chi2 with 1 degree of freedom

// Row datasets of /fit that hold one value per free parameter, per patient.
const char* const kPerParam[] = {"estimate", "std_error", "ci95_low", "ci95_high"};

// `v` padded with NaN (or cut) to n values: a failed patient's vectors may be shorter.
std::vector<double> sized(const std::vector<double>& v, std::size_t n) {
  std::vector<double> out(n, kNaN);
  for (std::size_t j = 0; j < n && j < v.size(); ++j) out[j] = v[j];
  return out;
}

void nan_rows(File& f, const std::string& d, std::size_t rows, std::size_t width) {
  const std::vector<double> v(rows * width, kNaN);
  if (rows > 0) f.write_rows(d, 0, v.data(), rows);
}
void int_rows(File& f, const std::string& d, std::size_t rows, std::size_t width, std::int64_t value) {
  const std::vector<std::int64_t> v(rows * width, value);
  if (rows > 0) f.write_rows(d, 0, v.data(), rows);
}
}  // namespace

void create_fit(File& f, const FitLayout& l) {
  const std::size_t N = l.N(), P = l.param_names.size(), K = l.profile_points, S = l.starts;
  if (P == 0 || l.age.size() != N || l.sex.size() != N || l.data_hash.size() != N || S == 0)
    throw std::invalid_argument("create_fit: patient_id, age, sex, data_hash must have N entries; P, S > 0");
  {  // the row datasets at their final extent in whole chunks of 256 rows (uncompressed), the strings
    auto chunks = [](std::size_t rows) { return (rows + 255) / 256 * 256; };
    const std::size_t row_values = chunks(N) * (4 * P + 2 * P * P + P + 6 + 2 * P * K) + chunks(N * S) * (2 * P + 4);
    std::size_t text = 0;
    for (const auto* v : {&l.patient_id, &l.sex, &l.data_hash, &l.param_names})
      for (const std::string& x : *v) text += x.size() + 16;
    f.reserve(8 * row_values + 2 * (8 * N + text) + kMetadataReserve);
  }
  f.create_group(kG);
  f.write_attr_string(kG, "model", l.model);
  f.write_attr_string(kG, "site", l.site);
  f.write_attr_string(kG, "settings_hash", l.settings_hash);
  if (!l.integrator.empty()) f.write_attr_string(kG, "integrator", l.integrator);
  if (!std::isnan(l.envelope_tol)) f.write_attr_double(kG, "envelope_tol", l.envelope_tol);
  f.write_strings(kG + "/param_names", l.param_names);
  f.write_strings(kG + "/patient_id", l.patient_id);
  f.write_doubles(kG + "/age", l.age);
  f.write_strings(kG + "/sex", l.sex);
  f.write_strings(kG + "/data_hash", l.data_hash);
  for (const char* d : kPerParam) {
    f.create_rows(kG + "/" + d, P, DType::Float64);
    nan_rows(f, kG + "/" + d, N, P);
  }
  for (const char* d : {"covariance", "correlation"}) {
    f.create_rows(kG + "/" + d, std::vector<std::size_t>{P, P}, DType::Float64);
    nan_rows(f, kG + "/" + d, N, P * P);
  }
  f.create_rows(kG + "/identifiable", P, DType::Int64);
  int_rows(f, kG + "/identifiable", N, P, 0);
  for (const char* d : {"cost", "rmse_mmHg", "wall_s"}) {
    f.create_rows(kG + "/" + d, 0, DType::Float64);
    nan_rows(f, kG + "/" + d, N, 1);
  }
  for (const char* d : {"iterations", "n_simulations"}) {
    f.create_rows(kG + "/" + d, 0, DType::Int64);
    int_rows(f, kG + "/" + d, N, 1, 0);
  }
  if (K > 0)
    for (const auto& name : l.param_names) {
      const std::string pg = kG + "/profiles/" + name;
      f.create_rows(pg + "/value", K, DType::Float64);
      f.create_rows(pg + "/chi2", K, DType::Float64);
      nan_rows(f, pg + "/value", N, K);
      nan_rows(f, pg + "/chi2", N, K);
      f.write_doubles(pg + "/threshold", {kChi2_95});
    }
  const std::string sg = kG + "/starts";
  f.create_rows(sg + "/patient_index", 0, DType::Int64);
  std::vector<std::int64_t> owner(N * S);
  for (std::size_t k = 0; k < N * S; ++k) owner[k] = static_cast<std::int64_t>(k / S);
  if (N > 0) f.write_rows(sg + "/patient_index", 0, owner.data(), N * S);
  for (const char* d : {"start", "end"}) {
    f.create_rows(sg + "/" + d, P, DType::Float64);
    nan_rows(f, sg + "/" + d, N * S, P);
  }
  f.create_rows(sg + "/cost", 0, DType::Float64);
  nan_rows(f, sg + "/cost", N * S, 1);
  f.create_rows(sg + "/iterations", 0, DType::Int64);
  int_rows(f, sg + "/iterations", N * S, 1, 0);
  f.create_rows(sg + "/status", 0, DType::Int64);
  int_rows(f, sg + "/status", N * S, 1, -1);
  f.create_rows(kG + "/status", 0, DType::Int64);
  int_rows(f, kG + "/status", N, 1, -1);
  f.flush();
}

std::vector<std::int64_t> read_fit_status(const File& f, const FitLayout& l) {
  auto differs = [&](const std::string& what) {
    throw InputError(f.path() + ": /fit/" + what + " differs from this fit's (was the file written by another configuration?)");
  };
  if (!f.exists(kG + "/status")) throw InputError(f.path() + ": no /fit/status to resume from");
  if (f.read_strings(kG + "/param_names") != l.param_names) differs("param_names");
  if (f.read_strings(kG + "/patient_id") != l.patient_id) differs("patient_id");
  if (f.shape(kG + "/starts/status") != std::vector<std::size_t>{l.N() * l.starts}) differs("starts (start count)");
  const bool has_profiles = f.exists(kG + "/profiles");
  if (has_profiles != (l.profile_points > 0) ||
      (has_profiles &&
       f.shape(kG + "/profiles/" + l.param_names[0] + "/value") != std::vector<std::size_t>{l.N(), l.profile_points}))
    differs("profiles");
  std::vector<std::int64_t> s = f.read_ints(kG + "/status").data;
  if (s.size() != l.N()) differs("status shape");
  return s;
}

std::vector<std::string> read_fit_data_hash(const File& f) {
  return f.exists(kG + "/data_hash") ? f.read_strings(kG + "/data_hash") : std::vector<std::string>{};
}

void commit_fit_patient(File& f, const FitLayout& l, std::size_t i, const FitRow& r) {
  const std::size_t P = l.param_names.size(), K = l.profile_points, S = l.starts;
  if (i >= l.N()) throw std::invalid_argument("commit_fit_patient: patient index out of range");
  // The rows exist since create_fit (rewritten in place); new are the trace and its message.
  f.reserve(2 * (5 * 8 * r.time_s.size() + r.message.size()) + kMetadataReserve);
  const std::vector<double>* per_param[] = {&r.estimate, &r.std_error, &r.ci95_low, &r.ci95_high};
  for (std::size_t k = 0; k < 4; ++k) f.write_rows(kG + "/" + kPerParam[k], i, sized(*per_param[k], P).data(), 1);
  f.write_rows(kG + "/covariance", i, sized(r.covariance, P * P).data(), 1);
  f.write_rows(kG + "/correlation", i, sized(r.correlation, P * P).data(), 1);
  std::vector<std::int64_t> ident(P, 0);
  for (std::size_t j = 0; j < P && j < r.identifiable.size(); ++j) ident[j] = r.identifiable[j];
  f.write_rows(kG + "/identifiable", i, ident.data(), 1);
  f.write_rows(kG + "/cost", i, &r.cost, 1);
  f.write_rows(kG + "/rmse_mmHg", i, &r.rmse_mmHg, 1);
  f.write_rows(kG + "/wall_s", i, &r.wall_s, 1);
  f.write_rows(kG + "/iterations", i, &r.iterations, 1);
  f.write_rows(kG + "/n_simulations", i, &r.simulations, 1);
  if (K > 0)
    for (std::size_t j = 0; j < P; ++j) {
      const std::string pg = kG + "/profiles/" + l.param_names[j];
      const std::vector<double> none;
      f.write_rows(pg + "/value", i, sized(j < r.profile_value.size() ? r.profile_value[j] : none, K).data(), 1);
      f.write_rows(pg + "/chi2", i, sized(j < r.profile_chi2.size() ? r.profile_chi2[j] : none, K).data(), 1);
    }
  for (std::size_t k = 0; k < S && k < r.starts.size(); ++k) {
    const FitRow::Start& st = r.starts[k];
    const std::size_t row = i * S + k;
    const std::int64_t status = static_cast<std::int64_t>(st.status);
    f.write_rows(kG + "/starts/start", row, sized(st.start, P).data(), 1);
    f.write_rows(kG + "/starts/end", row, sized(st.end, P).data(), 1);
    f.write_rows(kG + "/starts/cost", row, &st.cost, 1);
    f.write_rows(kG + "/starts/iterations", row, &st.iterations, 1);
    f.write_rows(kG + "/starts/status", row, &status, 1);
  }
  const std::string tg = kG + "/traces/" + l.patient_id[i];
  const std::size_t T = r.time_s.size();
  f.create_group(tg);
  f.write_doubles(tg + "/time_s", r.time_s);
  f.write_doubles(tg + "/sbp_model", sized(r.sbp_model, T));
  f.write_doubles(tg + "/dbp_model", sized(r.dbp_model, T));
  f.write_doubles(tg + "/sbp_data", sized(r.sbp_data, T));
  f.write_doubles(tg + "/dbp_data", sized(r.dbp_data, T));
  f.write_attr_string(tg, "message", r.message);
  f.flush();
  const std::int64_t status = static_cast<std::int64_t>(r.status);
  f.write_rows(kG + "/status", i, &status, 1);
  f.flush();
}

void finish_fit(File& f, const FitLayout& l) {
  const std::vector<std::int64_t> s = f.read_ints(kG + "/status").data;
  std::vector<std::string> msg(l.N());
  std::size_t text = 0;
  for (std::size_t i = 0; i < l.N(); ++i) {
    if (s[i] >= 0) msg[i] = f.read_attr_string(kG + "/traces/" + l.patient_id[i], "message");
    text += msg[i].size() + 16;
  }
  f.reserve(2 * text + kMetadataReserve);
  f.write_strings(kG + "/message", msg);
  f.flush();
}

std::string part_path(const std::string& out) { return out + ".part"; }

}  // namespace cvsid::results
