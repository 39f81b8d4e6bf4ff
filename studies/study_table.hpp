// A study's layout and analysis as the plain tables results/study_io.hpp writes (results/ takes
// plain types only). Header-only: the study runner (studies/study_runner.hpp) and the Python
// module write through it.
#pragma once
#include <cstdint>
#include <string>
#include <utility>

#include "core/vocabulary.hpp"
#include "results/study_io.hpp"
#include "studies/design.hpp"
#include "studies/study.hpp"

namespace cvsid::studies {

inline results::StudyLayout layout_of(const studies::StudyConfig& c, const studies::Design& d) {
  results::StudyLayout l;
  l.param_names = studies::factor_names(c);
  l.output_names = studies::output_names(c);
  l.samples = d.values;
  l.model = std::string(to_string(c.model));
  l.design = std::string(to_string(d.kind));
  l.protocol = c.protocol;
  l.N = d.N, l.r = d.r, l.levels = d.levels, l.seed = static_cast<std::int64_t>(c.seed);
  return l;
}

// The analysis as results/study_io.hpp's plain table, in the order docs/schema.md lists it.
inline results::StudyAnalysis analysis_table(studies::Analysis&& a) {
  results::StudyAnalysis t;
  if (a.sobol)
    t.indices = {{"sobol/S1", std::move(a.sobol->S1)}, {"sobol/ST", std::move(a.sobol->ST)},
                 {"sobol/S1_conf", std::move(a.sobol->S1_conf)}, {"sobol/ST_conf", std::move(a.sobol->ST_conf)}};
  if (a.morris)
    for (auto& [n, v] : {std::pair{"morris/mu_star", &a.morris->mu_star}, std::pair{"morris/mu", &a.morris->mu},
                         std::pair{"morris/sigma", &a.morris->sigma}})
      t.indices.emplace_back(n, std::move(*v));
  t.age = std::move(a.age), t.sex = std::move(a.sex);
  t.covariate_params = std::move(a.covariate_params), t.covariate_values = std::move(a.covariate_values);
  return t;
}

}  // namespace cvsid::studies
