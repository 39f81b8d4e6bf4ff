#include "cli/population_scm.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/error.hpp"

namespace cvsid::cli {

std::string ScmSettings::full_text() const {
  std::vector<studies::CovariateRelation> all = base;
  all.insert(all.end(), candidates.begin(), candidates.end());
  return studies::covariate_text(all);
}

std::string ScmSettings::model_text(const std::vector<std::size_t>& included, bool with_base) const {
  std::vector<studies::CovariateRelation> m = with_base ? base : std::vector<studies::CovariateRelation>{};
  for (std::size_t k : included) m.push_back(candidates.at(k));
  return studies::covariate_text(m);
}

ScmSettings parse_scm(const FitArgs& a) {
  ScmSettings s;
  if (a.scm.empty()) return s;
  if (!a.candidates.empty())
    throw InputError("--scm " + a.scm + ": not used with --candidates (the search varies the covariates of one free set)");
  s.base = studies::covariate_relations(a.covariates, "--covariates");
  s.candidates = studies::covariate_relations(a.scm, "--scm");
  for (const auto& r : s.candidates)
    if (std::find(s.base.begin(), s.base.end(), r) != s.base.end())
      throw InputError("--scm " + a.scm + ": " + r.label() + " is already in --covariates (the base model): nothing to test");
  s.options.validate();
  return s;
}

fitting::ScmResult run_scm_search(const ScmSettings& s,
                                  const std::function<const fitting::PopulationResult&(const std::string&, std::size_t)>& fit,
                                  bool lead) {
  std::size_t count = 0;
  const auto one = [&](const std::vector<std::size_t>& included) {
    const fitting::PopulationResult& r = fit(s.model_text(included), count++);
    fitting::ScmFit f;
    f.ok = r.n_patients_used > 0 && std::isfinite(r.m2ll);
    f.m2ll = r.m2ll, f.n_params = r.n_params, f.n_obs = r.n_obs, f.converged = r.converged;
    f.message = f.ok ? r.message : "no patient could be evaluated" + (r.message.empty() ? "" : ": " + r.message);
    return f;
  };
  fitting::ScmResult r = fitting::run_scm(s.candidates.size(), one, s.options);
  if (lead)
    for (const auto& st : r.steps)
      if (st.accepted)
        std::fprintf(stderr, "cvsid fit --population: --scm %s step %d: %s %s (delta -2LL %.3f, df %d, p %.3g)\n",
                     fitting::to_string(st.phase), st.step, st.phase == fitting::ScmPhase::forward ? "added" : "removed",
                     s.candidates[static_cast<std::size_t>(st.relation)].label().c_str(), st.delta, st.df, st.p_value);
  return r;
}

results::PopulationScmTable scm_table(const fitting::ScmResult& r, const ScmSettings& s) {
  results::PopulationScmTable t;
  t.candidates = s.model_text([&] {
    std::vector<std::size_t> all(s.candidates.size());
    for (std::size_t k = 0; k < all.size(); ++k) all[k] = k;
    return all;
  }(), false);
  t.base = studies::covariate_text(s.base);
  t.forward_model = s.model_text(r.forward_model);
  t.final_model = s.model_text(r.final_model);
  t.p_forward = s.options.p_forward, t.p_backward = s.options.p_backward;
  t.models_fitted = r.models_fitted;
  for (const auto& st : r.steps) {
    t.phase.emplace_back(fitting::to_string(st.phase));
    t.step.push_back(st.step);
    t.relation.push_back(st.relation < 0 ? "" : s.candidates[static_cast<std::size_t>(st.relation)].label());
    t.model.push_back(s.model_text(st.model));
    t.m2ll_reference.push_back(st.m2ll_reference), t.m2ll.push_back(st.m2ll), t.delta.push_back(st.delta);
    t.df.push_back(st.df), t.p_value.push_back(st.p_value);
    t.accepted.push_back(st.accepted ? 1 : 0), t.usable.push_back(st.usable ? 1 : 0);
    t.message.push_back(st.message);
  }
  return t;
}

}  // namespace cvsid::cli
