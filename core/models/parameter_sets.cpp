#include "core/models/parameter_sets.hpp"

#include "base/error.hpp"
#include "core/models/closed_loop.hpp"

namespace cvsid::models {

std::span<const ParamSet> parameter_sets(std::string_view model_name) {
  if (model_name == ClosedLoop::name) return ClosedLoop::parameter_sets();
  return {};
}

std::string parameter_set_names(std::string_view model_name) {
  std::string s(kDefaultSet);
  for (const ParamSet& ps : parameter_sets(model_name)) s += std::string(",") + ps.name;
  return s;
}

std::vector<double> set_defaults(std::span<const ParamInfo> table, std::string_view model_name, std::string_view set,
                                 const std::string& context) {
  std::vector<double> p = default_params(table);
  if (set.empty() || set == kDefaultSet) return p;
  for (const ParamSet& ps : parameter_sets(model_name)) {
    if (set != ps.name) continue;
    for (const ParamValue& v : ps.values) {
      const int i = find_param(table, v.name);
      if (i < 0) throw std::logic_error("parameter set " + std::string(ps.name) + ": no parameter " + v.name);
      check_param(table[static_cast<std::size_t>(i)], v.value, context + " " + ps.name);
      p[static_cast<std::size_t>(i)] = v.value;
    }
    return p;
  }
  throw InputError(context + " " + std::string(set) + ": unknown parameter set for model " + std::string(model_name) +
                   " (known: " + parameter_set_names(model_name) + ")");
}

}  // namespace cvsid::models
