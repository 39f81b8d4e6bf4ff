// Stepwise covariate modelling (SCM) of a population fit, as PsN's scm runs it (fitting/README.md
// "Stepwise covariate modelling"): over a list of candidate parameter-covariate relations,
//   forward inclusion: from the base model, fit the current model plus each relation not in it;
//     the one with the smallest likelihood-ratio p-value is added if p < p_forward (0.05);
//     repeated until no remaining relation is significant (or none is left);
//   backward elimination: from the forward model, fit it without each relation added forward;
//     the one with the largest p-value is removed if p >= p_backward (0.01); repeated until
//     every remaining relation is significant at p_backward.
// The statistic is the drop of the population -2LL, -2LL(smaller) - -2LL(larger), against
// chi-square with df = the difference in estimated parameters (fitting::chi2_survival).
// Ties in p (e.g. both 0 in double precision) go to the larger drop, then to the earlier
// relation in the list, so the path is deterministic.
//
// The algorithm knows nothing of models: `fit` fits the base model plus the relations it is
// given (indices into the candidate list, ascending) and returns the -2LL, the number of
// estimated parameters and the number of readings. A model is fitted once per set of relations
// (the backward phase's first comparisons are models the forward phase fitted). A model that
// cannot be fitted (ok false), or whose readings differ from its reference's (the -2LLs would
// not be comparable, e.g. patients excluded by an empty covariate cell), is recorded with its
// reason and never chosen. The base model must be fitted: otherwise no step is taken.
// Thread-safety: run_scm calls `fit` from the calling thread only, one model at a time.
#pragma once
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

namespace cvsid::fitting {

// What one covariate model's fit returns to the search.
struct ScmFit {
  bool ok = false;        // false: not fitted (message says why)
  double m2ll = 0;        // population -2 log-likelihood at the estimate
  int n_params = 0;       // estimated parameters (k)
  long n_obs = 0;         // readings the -2LL is over
  bool converged = false;  // reported in the step's message when false; the -2LL is still used
  std::string message;
};

// Fits the base model plus the candidate relations `included` (ascending indices).
using ScmFitFn = std::function<ScmFit(const std::vector<std::size_t>& included)>;

struct ScmOptions {
  double p_forward = 0.05;   // add a relation when its p < p_forward
  double p_backward = 0.01;  // keep a relation when its p < p_backward, else remove the weakest
  // InputError naming the field, its value and the rule 0 < p_backward <= p_forward < 1.
  void validate() const;
};

enum class ScmPhase { base, forward, backward };
const char* to_string(ScmPhase p);

// One tested model: the reference plus (forward) or minus (backward) one relation.
struct ScmStep {
  ScmPhase phase = ScmPhase::base;
  int step = 0;                  // 1, 2, ... within the phase; 0 for the base model
  long relation = -1;            // index into the candidates; -1 for the base model
  std::vector<std::size_t> model;  // the relations of the tested model
  double m2ll_reference = 0;     // -2LL of the model the step starts from
  double m2ll = 0;               // -2LL of the tested model
  double delta = 0;              // -2LL(smaller) - -2LL(larger): the likelihood-ratio statistic
  int df = 0;                    // parameters the relation adds
  double p_value = 1;            // P(chi2_df > delta)
  bool accepted = false;         // forward: the relation was added; backward: it was removed
  bool usable = false;           // the model was fitted and comparable (else never chosen)
  std::string message;           // the fit's message, or why the model is not usable
};

struct ScmResult {
  std::vector<ScmStep> steps;                // base, then every tested model in order
  std::vector<std::size_t> forward_model;    // relations after forward inclusion
  std::vector<std::size_t> final_model;      // after backward elimination
  ScmFit final_fit;                          // the final model's fit (ok false: base not fitted)
  int models_fitted = 0;                     // distinct models `fit` was called for
};

// Runs the search over `n_candidates` relations (see the header comment). Throws InputError
// for bad options; a model's failure is its step's message.
ScmResult run_scm(std::size_t n_candidates, const ScmFitFn& fit, const ScmOptions& opt);

}  // namespace cvsid::fitting
