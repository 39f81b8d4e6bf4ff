#include "core/params.hpp"
#include "base/format.hpp"

#include <charconv>
#include <cmath>
#include <map>
#include <sstream>
#include <stdexcept>

#include "base/error.hpp"
#include "base/limits.hpp"

namespace cvsid {

int find_param(std::span<const ParamInfo> table, std::string_view name) {
  for (size_t i = 0; i < table.size(); ++i)
    if (name == table[i].name) return static_cast<int>(i);
  return -1;
}


void check_param(const ParamInfo& info, double value, const std::string& context) {
  std::string head = context + ": " + info.name + "=" + significant(value, 12) + " ";
  if (!std::isfinite(value)) throw InputError(head + "is not a finite number");
  switch (info.rule) {
    case Rule::Positive:
      if (!(value > 0)) throw InputError(head + "must be > 0 (" + info.what + ")");
      break;
    case Rule::NonNegative:
      if (!(value >= 0)) throw InputError(head + "must be >= 0 (" + info.what + ")");
      break;
    case Rule::Fraction:
      if (!(value >= 0 && value <= 1)) throw InputError(head + "must be within [0, 1] (" + info.what + ")");
      break;
    case Rule::Any:
      break;
  }
  if (info.value != 0 && !(std::abs(value) <= limits::kMaxParamFactor * std::abs(info.value)))
    throw InputError(head + "is implausible: at most " + significant(limits::kMaxParamFactor) + " x its default " +
                     significant(info.value) + " in magnitude (" + info.what + ")");
}

void check_relations(std::span<const ParamInfo> table, std::span<const double> values, const std::string& context) {
  struct Less {
    const char *a, *b, *why;
  };
  static constexpr Less kRules[] = {
      {"Tsys", "T", "systole is part of the beat"},
      {"Pd_lv", "Ps_lv", "diastolic source pressure below systolic"},
      {"Pd_rv", "Ps_rv", "diastolic source pressure below systolic"},
  };
  for (const Less& r : kRules) {
    const int a = find_param(table, r.a), b = find_param(table, r.b);
    if (a < 0 || b < 0 || values[a] < values[b]) continue;
    throw InputError(context + ": " + r.a + "=" + significant(values[a], 12) + " must be < " + r.b + "=" + significant(values[b], 12) + " (" +
                     r.why + ")");
  }
}

std::vector<double> default_params(std::span<const ParamInfo> table) {
  std::vector<double> v;
  v.reserve(table.size());
  for (const auto& p : table) v.push_back(p.value);
  return v;
}

std::string param_names(std::span<const ParamInfo> table) {
  std::string s;
  for (const auto& p : table) {
    if (!s.empty()) s += ",";
    s += p.name;
  }
  return s;
}

void apply_assignments(std::span<const ParamInfo> table, const std::vector<std::string>& assigns,
                       std::vector<double>& values, const std::string& model_name,
                       const std::string& context) {
  for (const auto& a : assigns) {
    auto eq = a.find('=');
    if (eq == std::string::npos || eq == 0)
      throw InputError(context + " " + a + ": expected NAME=VALUE");
    std::string name = a.substr(0, eq), text = a.substr(eq + 1);
    int i = find_param(table, name);
    if (i < 0)
      throw InputError(context + " " + a + ": unknown parameter '" + name + "' for model " + model_name +
                       " (known: " + param_names(table) + ")");
    double v = 0;
    auto [ptr, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
    if (ec != std::errc() || ptr != text.data() + text.size())
      throw InputError(context + " " + a + ": value '" + text + "' of " + name + " is not a number");
    check_param(table[i], v, context);
    values[i] = v;
  }
  check_relations(table, values, context);
}

std::vector<std::vector<double>> instance_params(const InstanceTable& t, std::span<const ParamInfo> table,
                                                 const std::vector<double>& base, std::string_view model_name) {
  const std::size_t N = t.ids.size(), C = t.columns.size();
  if (t.values.size() != N * C || (!t.lines.empty() && t.lines.size() != N))
    throw std::invalid_argument("instance_params: values must be N x C and lines N (or empty)");
  const bool file = !t.lines.empty();
  const std::size_t first_col = t.id_column ? 2 : 1;  // file column of columns[0]
  auto row = [&](std::size_t r) {
    if (file) return t.source + ":" + std::to_string(t.lines[r]);
    return t.source + " row " + std::to_string(r) + (t.ids[r].empty() ? "" : " (" + t.ids[r] + ")");
  };
  auto cell = [&](std::size_t r, std::size_t file_col) {
    return file ? row(r) + ":" + std::to_string(file_col) : row(r);
  };
  std::vector<int> col(C);
  for (std::size_t c = 0; c < C; ++c) {
    col[c] = find_param(table, t.columns[c]);
    if (col[c] < 0)
      throw InputError((file ? t.source + ":" + std::to_string(t.header_line) + ":" + std::to_string(first_col + c) : t.source) +
                       ": unknown column '" + t.columns[c] + "' for model " + std::string(model_name) +
                       " (known: instance_id," + param_names(table) + ")");
  }
  if (N == 0) throw InputError(t.source + ": no data rows (one row per instance expected)");
  std::map<std::string, std::size_t> seen;  // id -> row
  std::vector<std::vector<double>> params(N, base);
  for (std::size_t r = 0; r < N; ++r) {
    if (t.ids[r].empty()) throw InputError(cell(r, 1) + ": empty instance_id");
    if (auto [it, fresh] = seen.emplace(t.ids[r], r); !fresh)
      throw InputError(cell(r, 1) + ": duplicate instance_id '" + t.ids[r] + "' (also at " +
                       (file ? "line " + std::to_string(t.lines[it->second]) : "row " + std::to_string(it->second)) + ")");
    for (std::size_t c = 0; c < C; ++c) {
      const double v = t.values[r * C + c];
      check_param(table[col[c]], v, cell(r, first_col + c));
      params[r][col[c]] = v;
    }
    check_relations(table, params[r], row(r));
  }
  return params;
}

}  // namespace cvsid
