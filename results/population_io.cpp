#include "results/population_io.hpp"

#include <cstdio>
#include <stdexcept>

namespace cvsid::results {

namespace {
const std::string kG = "/population";

void need(std::size_t got, std::size_t want, const char* what) {
  if (got != want)
    throw std::invalid_argument(std::string("write_population: ") + what + " has " + std::to_string(got) +
                                " values, expected " + std::to_string(want));
}
void write_scm(File& f, const std::string& g, const PopulationScmTable& t) {
  const std::size_t S = t.phase.size();
  for (const auto* v : {&t.relation, &t.model, &t.message}) need(v->size(), S, "scm labels");
  for (const auto* v : {&t.step, &t.df, &t.accepted, &t.usable}) need(v->size(), S, "scm steps");
  for (const auto* v : {&t.m2ll_reference, &t.m2ll, &t.delta, &t.p_value}) need(v->size(), S, "scm values");
  f.create_group(g);
  f.write_attr_string(g, "candidates", t.candidates);
  f.write_attr_string(g, "base", t.base);
  f.write_attr_string(g, "forward_model", t.forward_model);
  f.write_attr_string(g, "final_model", t.final_model);
  f.write_attr_double(g, "p_forward", t.p_forward);
  f.write_attr_double(g, "p_backward", t.p_backward);
  f.write_attr_int(g, "models_fitted", t.models_fitted);
  f.write_strings(g + "/phase", t.phase);
  f.write_ints(g + "/step", t.step);
  f.write_strings(g + "/relation", t.relation);
  f.write_strings(g + "/model", t.model);
  f.write_doubles(g + "/m2ll_reference", t.m2ll_reference);
  f.write_doubles(g + "/m2ll", t.m2ll);
  f.write_doubles(g + "/delta", t.delta);
  f.write_ints(g + "/df", t.df);
  f.write_doubles(g + "/p_value", t.p_value);
  f.write_ints(g + "/accepted", t.accepted);
  f.write_ints(g + "/usable", t.usable);
  f.write_strings(g + "/message", t.message);
}
}  // namespace

void write_population(File& f, const PopulationTable& t) {
  const std::size_t T = t.theta_names.size(), R = t.random_names.size(), N = t.patient_id.size(),
                    M = t.reading_patient.size(), C = t.candidate.size(), L = t.lrt_smaller.size();
  for (const auto* v : {&t.theta, &t.theta_se, &t.theta_ci95_low, &t.theta_ci95_high}) need(v->size(), T, "theta");
  for (const auto* v : {&t.theta_kind, &t.theta_param, &t.theta_term}) need(v->size(), T, "theta labels");
  need(t.theta_cov.size(), T * T, "theta_cov");
  for (const auto* v : {&t.omega, &t.omega_se, &t.omega_ci95_low, &t.omega_ci95_high, &t.shrinkage}) need(v->size(), R, "omega");
  for (const auto* v : {&t.age, &t.rmse_mmHg}) need(v->size(), N, "patients");
  for (const auto* v : {&t.status, &t.n_readings, &t.patient_simulations}) need(v->size(), N, "patients");
  need(t.sex.size(), N, "sex");
  need(t.patient_message.size(), N, "message");
  for (const auto* v : {&t.eta, &t.eta_se, &t.individual, &t.population, &t.population_ci95_low, &t.population_ci95_high})
    need(v->size(), N * R, "per-patient estimates");
  for (const auto* v : {&t.reading_time_s, &t.observed, &t.ipred, &t.pred}) need(v->size(), M, "readings");
  need(t.reading_kind.size(), M, "reading_kind");
  need(t.outer_wall_s.size(), t.m2ll_trace.size(), "outer_wall_s");
  need(t.step_halvings.size(), t.m2ll_trace.size(), "step_halvings");
  need(t.step_extrapolation.size(), t.m2ll_trace.size(), "step_extrapolation");
  need(t.step_newton.size(), t.m2ll_trace.size(), "step_newton");
  for (const auto* v : {&t.omega_matrix, &t.omega_correlation, &t.omega_correlation_se}) need(v->size(), R * R, "omega matrix");
  for (const auto* v : {&t.candidate_m2ll, &t.candidate_aic, &t.candidate_aicc, &t.candidate_bic}) need(v->size(), C, "candidates");
  for (const auto* v : {&t.candidate_n_params, &t.candidate_n_obs}) need(v->size(), C, "candidates");
  need(t.candidate_message.size(), C, "candidate_message");
  need(t.lrt_larger.size(), L, "lrt");
  need(t.lrt_df.size(), L, "lrt");
  {  // the table's values (8 bytes each, strings with their heap entries), twice over
    std::size_t text = 0;
    for (const auto* v : {&t.patient_message, &t.reading_kind, &t.candidate_message, &t.sex, &t.patient_id})
      for (const std::string& x : *v) text += x.size() + 16;
    std::size_t values = T * (T + 8) + 5 * R + N * (6 * R + 8) + 8 * M + 4 * t.m2ll_trace.size() + 10 * C + 5 * L;
    if (t.scm) {
      values += 8 * t.scm->phase.size();
      for (const auto* v : {&t.scm->phase, &t.scm->relation, &t.scm->model, &t.scm->message})
        for (const std::string& x : *v) text += x.size() + 16;
    }
    f.reserve(2 * (8 * values + text) + kMetadataReserve);
  }
  need(t.lrt_statistic.size(), L, "lrt");
  need(t.lrt_p_value.size(), L, "lrt");

  f.create_group(kG);
  f.write_attr_int(kG, "population_version", kPopulationVersion);
  f.write_attr_string(kG, "model", t.model);
  f.write_attr_string(kG, "site", t.site);
  f.write_attr_string(kG, "method", t.method);
  f.write_attr_string(kG, "message", t.message);
  f.write_attr_int(kG, "converged", t.converged ? 1 : 0);
  f.write_attr_int(kG, "sigma_known", t.sigma_known ? 1 : 0);
  f.write_attr_int(kG, "outer_iterations", t.outer_iterations);
  f.write_attr_int(kG, "n_params", t.n_params);
  f.write_attr_int(kG, "n_obs", t.n_obs);
  f.write_attr_int(kG, "n_patients", static_cast<std::int64_t>(N));
  f.write_attr_int(kG, "n_patients_used", t.n_patients_used);
  f.write_attr_int(kG, "n_simulations", t.simulations);
  f.write_attr_double(kG, "m2ll", t.m2ll);
  f.write_attr_double(kG, "aic", t.aic);
  f.write_attr_double(kG, "aicc", t.aicc);
  f.write_attr_double(kG, "bic", t.bic);
  f.write_attr_double(kG, "wall_s", t.wall_s);

  f.write_strings(kG + "/theta_names", t.theta_names);
  f.write_strings(kG + "/theta_kind", t.theta_kind);
  f.write_strings(kG + "/theta_param", t.theta_param);
  f.write_strings(kG + "/theta_term", t.theta_term);
  f.write_doubles(kG + "/theta", t.theta);
  f.write_doubles(kG + "/theta_se", t.theta_se);
  f.write_doubles(kG + "/theta_ci95_low", t.theta_ci95_low);
  f.write_doubles(kG + "/theta_ci95_high", t.theta_ci95_high);
  f.write_doubles(kG + "/theta_cov", t.theta_cov, {T, T});
  f.write_strings(kG + "/random_names", t.random_names);
  f.write_doubles(kG + "/omega", t.omega);
  f.write_doubles(kG + "/omega_se", t.omega_se);
  f.write_doubles(kG + "/omega_ci95_low", t.omega_ci95_low);
  f.write_doubles(kG + "/omega_ci95_high", t.omega_ci95_high);
  f.write_doubles(kG + "/shrinkage", t.shrinkage);
  f.write_attr_string(kG, "omega_structure", t.omega_structure);
  f.write_doubles(kG + "/omega_matrix", t.omega_matrix, {R, R});
  f.write_doubles(kG + "/omega_correlation", t.omega_correlation, {R, R});
  f.write_doubles(kG + "/omega_correlation_se", t.omega_correlation_se, {R, R});
  f.write_doubles(kG + "/sigma_mmHg", {t.sigma, t.sigma_se, t.sigma_ci95_low, t.sigma_ci95_high});
  f.write_doubles(kG + "/m2ll_trace", t.m2ll_trace);
  f.write_doubles(kG + "/outer_wall_s", t.outer_wall_s);
  f.write_ints(kG + "/step_halvings", t.step_halvings);
  f.write_doubles(kG + "/step_extrapolation", t.step_extrapolation);
  f.write_ints(kG + "/step_newton", t.step_newton);

  const std::string pg = kG + "/patients";
  f.write_strings(pg + "/patient_id", t.patient_id);
  f.write_doubles(pg + "/age", t.age);
  f.write_strings(pg + "/sex", t.sex);
  f.write_ints(pg + "/status", t.status);
  f.write_strings(pg + "/message", t.patient_message);
  f.write_ints(pg + "/n_readings", t.n_readings);
  f.write_ints(pg + "/n_simulations", t.patient_simulations);
  f.write_doubles(pg + "/rmse_mmHg", t.rmse_mmHg);
  for (auto [name, v] : {std::pair{"eta", &t.eta}, std::pair{"eta_se", &t.eta_se}, std::pair{"individual", &t.individual},
                         std::pair{"population", &t.population}, std::pair{"population_ci95_low", &t.population_ci95_low},
                         std::pair{"population_ci95_high", &t.population_ci95_high}})
    f.write_doubles(pg + "/" + name, *v, {N, R});

  const std::string rg = kG + "/readings";
  f.write_ints(rg + "/patient_index", t.reading_patient);
  f.write_strings(rg + "/kind", t.reading_kind);
  f.write_doubles(rg + "/time_s", t.reading_time_s);
  f.write_doubles(rg + "/observed", t.observed);
  f.write_doubles(rg + "/ipred", t.ipred);
  f.write_doubles(rg + "/pred", t.pred);

  if (C > 0) {
    const std::string cg = kG + "/selection";
    f.create_group(cg);
    f.write_attr_string(cg, "mode", t.selection_mode);
    f.write_attr_string(cg, "chosen", t.chosen);
    f.write_strings(cg + "/candidate", t.candidate);
    f.write_ints(cg + "/n_params", t.candidate_n_params);
    f.write_ints(cg + "/n_obs", t.candidate_n_obs);
    f.write_doubles(cg + "/m2ll", t.candidate_m2ll);
    f.write_doubles(cg + "/aic", t.candidate_aic);
    f.write_doubles(cg + "/aicc", t.candidate_aicc);
    f.write_doubles(cg + "/bic", t.candidate_bic);
    f.write_strings(cg + "/message", t.candidate_message);
    if (L > 0) {
      f.write_strings(cg + "/lrt_smaller", t.lrt_smaller);
      f.write_strings(cg + "/lrt_larger", t.lrt_larger);
      f.write_ints(cg + "/lrt_df", t.lrt_df);
      f.write_doubles(cg + "/lrt_statistic", t.lrt_statistic);
      f.write_doubles(cg + "/lrt_p_value", t.lrt_p_value);
    }
  }
  if (t.scm) write_scm(f, kG + "/scm", *t.scm);
  if (t.diagnostics) write_population_diagnostics(f, kG + "/diagnostics", *t.diagnostics);
  f.flush();
}

namespace {
std::string candidate_group(std::int64_t c) { return kPopulationProgress + "/candidate_" + std::to_string(c); }
}  // namespace

void write_population_checkpoint(File& f, const std::string& settings_hash, std::int64_t candidate,
                                 const PopulationCheckpointTable& t) {
  need(t.eta.size(), t.n_patients * t.omega.size(), "checkpoint eta");
  need(t.outer_wall_s.size(), t.m2ll_trace.size(), "checkpoint outer_wall_s");
  need(t.step_halvings.size(), t.m2ll_trace.size(), "checkpoint step_halvings");
  need(t.step_extrapolation.size(), t.m2ll_trace.size(), "checkpoint step_extrapolation");
  f.reserve(2 * 8 * (t.beta.size() + t.phi.size() + t.omega.size() + t.eta.size() + 4 * t.m2ll_trace.size() +
                     t.last_step.size()) +
            2 * t.message.size() + kMetadataReserve);
  if (!f.exists(kPopulationProgress)) {
    f.create_group(kPopulationProgress);
    f.write_attr_string(kPopulationProgress, "settings_hash", settings_hash);
  } else if (f.read_attr_string(kPopulationProgress, "settings_hash") != settings_hash) {
    // The caller compares the settings before it resumes (population_progress_hash): a programming error.
    throw std::invalid_argument("write_population_checkpoint: the file's progress is of other settings");
  }
  char name[32];
  std::snprintf(name, sizeof name, "/iteration_%04lld%s", static_cast<long long>(t.outer_iterations),
                t.finished ? "_end" : "");
  std::string g = candidate_group(candidate) + name;
  while (f.exists(g)) g += "+";  // a group a killed run left (without its marker) stays; sorts before the next
  f.create_group(g);
  f.write_doubles(g + "/beta", t.beta);
  f.write_doubles(g + "/phi", t.phi);
  f.write_doubles(g + "/omega", t.omega);
  if (!t.omega_corr.empty()) f.write_doubles(g + "/omega_corr", t.omega_corr, {t.omega.size(), t.omega.size()});
  if (!t.step_newton.empty()) f.write_ints(g + "/step_newton", t.step_newton);
  f.write_doubles(g + "/eta", t.eta, {t.n_patients, t.omega.size()});
  f.write_doubles(g + "/m2ll_trace", t.m2ll_trace);
  f.write_doubles(g + "/outer_wall_s", t.outer_wall_s);
  f.write_ints(g + "/step_halvings", t.step_halvings);
  f.write_doubles(g + "/step_extrapolation", t.step_extrapolation);
  f.write_doubles(g + "/last_step", t.last_step);
  if (!t.patient_simulations.empty()) f.write_ints(g + "/n_simulations", t.patient_simulations);
  f.write_attr_double(g, "sigma", t.sigma);
  f.write_attr_int(g, "outer_iterations", t.outer_iterations);
  f.write_attr_int(g, "finished", t.finished ? 1 : 0);
  f.write_attr_int(g, "converged", t.converged ? 1 : 0);
  f.write_attr_string(g, "message", t.message);
  f.write_attr_int(g, "complete", 1);  // last: the commit marker
  f.flush();
}

std::string population_progress_hash(const File& f) {
  return f.exists(kPopulationProgress) ? f.read_attr_string(kPopulationProgress, "settings_hash") : std::string();
}

std::optional<PopulationCheckpointTable> read_population_checkpoint(const File& f, std::int64_t candidate) {
  const std::string cg = candidate_group(candidate);
  if (!f.exists(cg)) return std::nullopt;
  std::vector<std::string> names = f.list(cg);  // sorted: iteration_0003 < iteration_0003+ < iteration_0003_end < iteration_0004
  for (auto it = names.rbegin(); it != names.rend(); ++it) {
    const std::string g = cg + "/" + *it;
    bool complete = false;
    try {
      complete = f.read_attr_int(g, "complete") == 1;
    } catch (const std::exception&) {  // no marker: cut off by a crash
    }
    if (!complete) continue;
    PopulationCheckpointTable t;
    t.beta = f.read_doubles(g + "/beta").data;
    t.phi = f.read_doubles(g + "/phi").data;
    t.omega = f.read_doubles(g + "/omega").data;
    if (f.exists(g + "/omega_corr")) t.omega_corr = f.read_doubles(g + "/omega_corr").data;
    if (f.exists(g + "/step_newton")) t.step_newton = f.read_ints(g + "/step_newton").data;
    const auto eta = f.read_doubles(g + "/eta");
    t.eta = eta.data;
    t.n_patients = eta.dims.empty() ? 0 : eta.dims[0];
    t.m2ll_trace = f.read_doubles(g + "/m2ll_trace").data;
    t.outer_wall_s = f.read_doubles(g + "/outer_wall_s").data;
    t.step_halvings = f.read_ints(g + "/step_halvings").data;
    t.step_extrapolation = f.read_doubles(g + "/step_extrapolation").data;
    t.last_step = f.read_doubles(g + "/last_step").data;
    if (f.exists(g + "/n_simulations")) t.patient_simulations = f.read_ints(g + "/n_simulations").data;
    t.sigma = f.read_attr_double(g, "sigma");
    t.outer_iterations = f.read_attr_int(g, "outer_iterations");
    t.finished = f.read_attr_int(g, "finished") == 1;
    t.converged = f.read_attr_int(g, "converged") == 1;
    t.message = f.read_attr_string(g, "message");
    return t;
  }
  return std::nullopt;
}

}  // namespace cvsid::results
