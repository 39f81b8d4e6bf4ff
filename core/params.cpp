#include "core/params.hpp"
#include "core/format.hpp"

#include <charconv>
#include <cmath>
#include <sstream>

#include "core/error.hpp"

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

}  // namespace cvsid
