// Covariate models of parameter studies: how age and sex change model parameters.
//
// A covariate model is a set of rules "PARAM = formula". Each formula is an arithmetic
// expression over the variables
//   age         years
//   sex_female  1 for women, 0 for men
//   ref         the parameter's reference value: its value in the sample before the covariate
//               model (the design's value if the parameter is a design factor, else the
//               configured/docs/model.md value)
//   <NAME>      any model parameter (docs/model.md name), also before the covariate model
// so rules never see each other's results and their order does not matter.
// The formulas' grammar: base/formula.hpp.
//
// The default model is docs/model.md's "Age and sex" (Kardos 2001; Laitinen 1998):
//   K2 = ref * exp(-0.03 * (age - 40)) * (sex_female == 1 && age < 50 ? 0.7 : 1)
// i.e. K2(age, sex) = K2_ref exp(-0.03 (age - 40)) f_sex, f_sex = 0.7 for women under 50, else 1.
//
// Thread-safety: a CovariateModel is immutable; apply is pure.
#pragma once
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "base/formula.hpp"
#include "core/params.hpp"

namespace cvsid::studies {

inline constexpr const char* kDefaultCovariateParam = "K2";
inline constexpr const char* kDefaultCovariateFormula =
    "ref * exp(-0.03 * (age - 40)) * (sex_female == 1 && age < 50 ? 0.7 : 1)";

struct CovariateRule {
  int param;        // index into the model's parameter table
  Formula formula;
};

class CovariateModel {
 public:
  CovariateModel() = default;
  // rules: (parameter name, formula) pairs; context prefixes messages (e.g. "study.toml:12:
  // covariate_model.K2"). InputError for an unknown parameter or a bad formula.
  CovariateModel(std::span<const ParamInfo> table, const std::vector<std::pair<std::string, std::string>>& rules,
                 const std::string& context);
  // The model with docs/model.md's default rule (kDefaultCovariateParam = kDefaultCovariateFormula).
  static CovariateModel model_default(std::span<const ParamInfo> table);
  // Applies every rule to `params` (values of the whole table, in table order).
  void apply(double age, double sex_female, std::span<double> params) const;
  const std::vector<CovariateRule>& rules() const { return rules_; }
  bool empty() const { return rules_.empty(); }

 private:
  std::vector<CovariateRule> rules_;
  std::size_t n_params_ = 0;
};

}  // namespace cvsid::studies
