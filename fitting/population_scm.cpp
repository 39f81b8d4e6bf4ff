#include "fitting/population_scm.hpp"

#include <algorithm>
#include <cmath>
#include <map>

#include "base/error.hpp"
#include "base/format.hpp"
#include "fitting/population.hpp"

namespace cvsid::fitting {

void ScmOptions::validate() const {
  if (!(p_forward > 0 && p_forward < 1))
    throw InputError("p_forward=" + shortest(p_forward) + ": must be within (0, 1)");
  if (!(p_backward > 0 && p_backward <= p_forward))
    throw InputError("p_backward=" + shortest(p_backward) + ": must be within (0, p_forward=" + shortest(p_forward) + "]");
}

const char* to_string(ScmPhase p) {
  switch (p) {
    case ScmPhase::base: return "base";
    case ScmPhase::forward: return "forward";
    case ScmPhase::backward: return "backward";
  }
  return "?";
}

namespace {

// Every model is fitted once: the backward phase starts from comparisons the forward phase made.
class ModelCache {
 public:
  ModelCache(const ScmFitFn& fit, int& count) : fit_(fit), count_(count) {}
  const ScmFit& operator()(std::vector<std::size_t> model) {
    std::sort(model.begin(), model.end());
    auto it = fits_.find(model);
    if (it == fits_.end()) {
      ++count_;
      it = fits_.emplace(model, fit_(model)).first;
    }
    return it->second;
  }

 private:
  const ScmFitFn& fit_;
  int& count_;
  std::map<std::vector<std::size_t>, ScmFit> fits_;
};

// The step comparing `smaller` with `larger` (one relation apart); `tested` is the one of the two
// the step fitted, `reference` the model it starts from.
ScmStep compare(ScmPhase phase, int step, std::size_t relation, const std::vector<std::size_t>& model,
                const ScmFit& reference, const ScmFit& tested, const ScmFit& smaller, const ScmFit& larger) {
  ScmStep s;
  s.phase = phase, s.step = step, s.relation = static_cast<long>(relation), s.model = model;
  s.m2ll_reference = reference.m2ll;
  s.message = tested.message;
  if (!tested.ok) {
    s.m2ll = NAN, s.delta = NAN, s.p_value = NAN;
    if (s.message.empty()) s.message = "not fitted";
    return s;
  }
  s.m2ll = tested.m2ll;
  s.delta = smaller.m2ll - larger.m2ll;
  s.df = larger.n_params - smaller.n_params;
  if (!tested.converged) s.message = "not converged" + (s.message.empty() ? "" : ": " + s.message);
  if (tested.n_obs != reference.n_obs) {
    s.p_value = NAN;
    s.message = "not comparable: " + std::to_string(tested.n_obs) + " readings, the reference model " +
                std::to_string(reference.n_obs) + (s.message.empty() ? "" : "; " + s.message);
    return s;
  }
  if (s.df < 1) {
    s.p_value = NAN;
    s.message = "not comparable: the relation adds " + std::to_string(s.df) + " parameters" +
                (s.message.empty() ? "" : "; " + s.message);
    return s;
  }
  // A -2LL that rises with an added parameter (an unconverged or poorly converged fit) is no
  // evidence for the relation: statistic 0, p 1.
  s.p_value = chi2_survival(std::max(s.delta, 0.0), s.df);
  s.usable = std::isfinite(s.m2ll);
  if (!s.usable) s.message = "-2LL is not finite" + (s.message.empty() ? "" : "; " + s.message);
  return s;
}

// Index in `steps` (from `first`) of the most significant usable step (forward) or the least
// significant (backward); -1 if none is usable.
long pick(const std::vector<ScmStep>& steps, std::size_t first, bool most_significant) {
  long best = -1;
  for (std::size_t k = first; k < steps.size(); ++k) {
    const ScmStep& s = steps[k];
    if (!s.usable) continue;
    if (best < 0) {
      best = static_cast<long>(k);
      continue;
    }
    const ScmStep& b = steps[static_cast<std::size_t>(best)];
    // forward: smaller p, then larger drop; backward: larger p, then smaller drop
    const bool better = most_significant ? (s.p_value < b.p_value || (s.p_value == b.p_value && s.delta > b.delta))
                                         : (s.p_value > b.p_value || (s.p_value == b.p_value && s.delta < b.delta));
    if (better) best = static_cast<long>(k);
  }
  return best;
}

}  // namespace

ScmResult run_scm(std::size_t n_candidates, const ScmFitFn& fit, const ScmOptions& opt) {
  opt.validate();
  ScmResult r;
  ModelCache model(fit, r.models_fitted);
  std::vector<std::size_t> current;
  ScmFit ref = model(current);
  {
    ScmStep b;
    b.m2ll_reference = b.m2ll = ref.m2ll, b.usable = ref.ok, b.message = ref.message, b.p_value = NAN;
    if (!ref.ok && b.message.empty()) b.message = "not fitted";
    r.steps.push_back(b);
  }
  r.final_fit = ref;
  if (!ref.ok) return r;
  for (int step = 1;; ++step) {  // forward inclusion
    const std::size_t first = r.steps.size();
    for (std::size_t c = 0; c < n_candidates; ++c) {
      if (std::find(current.begin(), current.end(), c) != current.end()) continue;
      std::vector<std::size_t> m = current;
      m.push_back(c);
      std::sort(m.begin(), m.end());
      const ScmFit& f = model(m);
      r.steps.push_back(compare(ScmPhase::forward, step, c, m, ref, f, ref, f));
    }
    const long best = pick(r.steps, first, true);
    if (best < 0 || !(r.steps[static_cast<std::size_t>(best)].p_value < opt.p_forward)) break;
    ScmStep& b = r.steps[static_cast<std::size_t>(best)];
    b.accepted = true;
    current = b.model;
    ref = model(current);
  }
  r.forward_model = current;
  for (int step = 1; !current.empty(); ++step) {  // backward elimination
    const std::size_t first = r.steps.size();
    for (std::size_t c : current) {
      std::vector<std::size_t> m;
      for (std::size_t x : current)
        if (x != c) m.push_back(x);
      const ScmFit& f = model(m);
      r.steps.push_back(compare(ScmPhase::backward, step, c, m, ref, f, f, ref));
    }
    const long worst = pick(r.steps, first, false);
    if (worst < 0 || r.steps[static_cast<std::size_t>(worst)].p_value < opt.p_backward) break;
    ScmStep& w = r.steps[static_cast<std::size_t>(worst)];
    w.accepted = true;
    current = w.model;
    ref = model(current);
  }
  r.final_model = current;
  r.final_fit = ref;
  return r;
}

}  // namespace cvsid::fitting
