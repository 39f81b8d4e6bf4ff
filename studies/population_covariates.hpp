// Covariates of a population fit (`cvsid fit --population --covariates`): which terms enter the
// log mean of each random parameter, and every patient's values of them, read from the cohort
// manifest.
//
// Text: "K2: age, sex, thaldur; T1: age" -- per random parameter (PARAM: term, term, ...) its
// terms; each adds a coefficient ("K2:thaldur") to ln PARAM = intercept + sum_k beta_k x_k + eta.
// A term is
//   age       age - 40 (years; the reference age of docs/model.md's covariate model)
//   sex       1 for women, 0 for men
//   NAME      an extra numeric column of the manifest (data/cohort.hpp): used as it is when its
//             values are all 0 or 1 (an indicator), else centred at the median of its non-empty
//             cells in the manifest, NAME - median (the centre is in the term's formula text,
//             e.g. "thaldur - 8.5"); not scaled, so the coefficient is the change of ln PARAM
//             per unit of the column
//   formula   any expression of studies/covariates.hpp over age, sex_female and the manifest's
//             extra columns, used as written (e.g. "(thalach - thalrest) / 10")
// Rules (cvsid::InputError, one line, naming the column and the rule):
//   - a parameter that is not random, a term that is not a known name or a valid formula;
//   - a column the manifest does not have ("--covariates K2: \"height\": <manifest>: column 'height'
//     is not in the manifest (extra columns: ...)"), a non-numeric cell
//     of a used column ("<manifest>:<line>: column database='cleveland' is not a number ...");
//   - a term that takes one value in every patient that has it (a constant column, or a
//     single-sex cohort with `sex`): its coefficient would not be identifiable;
//   - a column named sex_female when there are covariates (it would shadow the built-in variable).
// An EMPTY cell of a used column is not an error: that patient has no covariate value and is
// excluded from the fit with the reason missing(i) ("covariate thaldur: empty cell at
// <manifest>:<line>"); the other patients are fitted.
// Thread-safety: immutable after construction.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "data/cohort.hpp"
#include "studies/covariates.hpp"

namespace cvsid::studies {

// Splits `s` at `sep` outside parentheses; trims blanks and tabs; drops empty items
// ("K2: age, max(age, 50)" at ',' -> "K2: age", "max(age, 50)").
std::vector<std::string> split_top_level(const std::string& s, char sep);

// One parameter-covariate relation of a covariate text: "K2: age, sex" holds (K2, age) and
// (K2, sex). The relations of stepwise covariate modelling (`--scm`, fitting/population_scm.hpp).
struct CovariateRelation {
  std::string param, term;
  std::string label() const { return param + ":" + term; }
  bool operator==(const CovariateRelation&) const = default;
};
// The relations of "PARAM: term, term; PARAM: term" in order. InputError naming `flag`, the
// text and the rule for a rule without ':' or terms, or a relation listed twice.
std::vector<CovariateRelation> covariate_relations(const std::string& text, const std::string& flag);
// The inverse: "K2: age, sex; k_w: age" (rules per parameter in order of first appearance).
std::string covariate_text(const std::vector<CovariateRelation>& relations);

struct CovariateTerm {
  std::string label;  // as given: "age", "sex", "thaldur" or the formula text
  Formula formula;    // what is evaluated (age - 40, sex_female, thaldur - 8.5, ...)
};

class PopulationCovariates {
 public:
  PopulationCovariates() = default;
  // random: the random parameters' names in --random order; random_flag: the --random text
  // (for messages). Reads the used columns of `cohort` (see the rules above).
  // flag: the option the text came from, for messages.
  PopulationCovariates(const std::string& text, const std::vector<std::string>& random, const std::string& random_flag,
                       const data::Cohort& cohort, const std::string& flag = "--covariates");

  std::size_t n_random() const { return terms_.size(); }
  const std::vector<CovariateTerm>& terms(std::size_t j) const { return terms_.at(j); }
  // Coefficients: per random parameter its intercept and its terms (B in all).
  std::size_t n_coefficients() const;
  // Term k of random parameter j for patient i (NaN when the patient has no value).
  double value(std::size_t i, std::size_t j, std::size_t k) const;
  // "" or why patient i has no covariate values (an empty cell); such a patient is excluded.
  const std::string& missing(std::size_t i) const { return missing_.at(i); }
  // Excludes also the patients `wider` excludes (same cohort): models compared by their -2LL
  // (stepwise covariate modelling) must be fitted to the same patients.
  void exclude_missing_of(const PopulationCovariates& wider);
  // Patient i's design X_i (n_random x n_coefficients, row-major): row j holds 1 at j's
  // intercept and j's term values in its block; zeros for a patient with missing(i).
  std::vector<double> design(std::size_t i) const;

 private:
  std::vector<std::vector<CovariateTerm>> terms_;  // per random parameter
  std::vector<std::vector<double>> vars_;          // per patient: the formula variables' values
  std::vector<std::string> missing_;               // per patient
};

}  // namespace cvsid::studies
