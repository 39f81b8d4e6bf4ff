#include "studies/covariates.hpp"

#include <algorithm>

#include "base/error.hpp"

namespace cvsid::studies {

namespace {

std::vector<std::string> variables(std::span<const ParamInfo> table) {
  std::vector<std::string> v{"age", "sex_female", "ref"};
  for (const auto& p : table) v.emplace_back(p.name);
  return v;
}

}  // namespace

CovariateModel::CovariateModel(std::span<const ParamInfo> table,
                               const std::vector<std::pair<std::string, std::string>>& rules, const std::string& context)
    : n_params_(table.size()) {
  const std::vector<std::string> vars = variables(table);
  for (const auto& [name, text] : rules) {
    const int i = find_param(table, name);
    if (i < 0) throw InputError(context + "." + name + ": not a model parameter (known: " + param_names(table) + ")");
    rules_.push_back({i, Formula(text, vars, context + "." + name)});
  }
}

CovariateModel CovariateModel::model_default(std::span<const ParamInfo> table) {
  return CovariateModel(table, {{kDefaultCovariateParam, kDefaultCovariateFormula}}, "covariate_model");
}

void CovariateModel::apply(double age, double sex_female, std::span<double> params) const {
  if (rules_.empty()) return;
  std::vector<double> vars(3 + n_params_);
  vars[0] = age;
  vars[1] = sex_female;
  std::copy(params.begin(), params.end(), vars.begin() + 3);
  std::vector<double> out(rules_.size());
  for (std::size_t k = 0; k < rules_.size(); ++k) {
    vars[2] = params[static_cast<std::size_t>(rules_[k].param)];  // ref: the value before the model
    out[k] = rules_[k].formula.eval(vars);
  }
  for (std::size_t k = 0; k < rules_.size(); ++k) params[static_cast<std::size_t>(rules_[k].param)] = out[k];
}

}  // namespace cvsid::studies
