#include "fitting/population_predict.hpp"

#include <algorithm>
#include <cmath>

#include "base/error.hpp"
#include "fitting/population_job.hpp"
#include "results/h5file.hpp"
#include "results/schema.hpp"

namespace cvsid::fitting {

void check_predict_settings(const PopulationSettings& s, bool resume, SettingNames names) {
  if (s.predict_from.empty()) return;
  const std::string flag = setting(names, "predict_from") + " " + s.predict_from;
  if (!s.candidates.empty())
    throw InputError(flag + ": the file holds one fitted model; " + setting(names, "candidates") + " would select among fits");
  if (!s.scm.empty())
    throw InputError(flag + ": " + setting(names, "scm") + " fits one model per step; a prediction keeps the file's model");
  if (s.bootstrap > 0)
    throw InputError(flag + ": " + setting(names, "bootstrap") + " refits the population; a prediction keeps the file's values");
  if (s.laplace_check)
    throw InputError(flag + ": " + setting(names, "laplace_check") + " moves the population values; a prediction keeps them");
  if (resume)
    throw InputError(flag + ": " + setting(names, "resume") + " continues a fit; a prediction runs once (rerun it without " +
                     setting(names, "resume") + ")");
}

namespace {

// The first position where `have` (the file) and `want` (the job) differ, as a message.
std::string first_difference(const std::vector<std::string>& have, const std::vector<std::string>& want,
                             const std::string& what) {
  for (std::size_t k = 0; k < std::max(have.size(), want.size()); ++k) {
    const std::string h = k < have.size() ? "'" + have[k] + "'" : "none", w = k < want.size() ? "'" + want[k] + "'" : "none";
    if (h != w) return what + " " + std::to_string(k + 1) + " is " + h + " in the file but " + w + " here";
  }
  return {};
}

}  // namespace

PopulationCheckpoint predict_checkpoint(const std::string& path, const PopulationOptions& job,
                                        const studies::PopulationCovariates& covariates, std::size_t n_patients,
                                        const std::string& flag) {
  const std::string where = path + ": " + flag + ": ";
  const std::string g = std::string(results::schema::kPopulation);
  const results::File f = results::File::open(path, results::Mode::ReadOnly);
  if (!f.exists(g)) throw InputError(where + "no " + g + " group (not the output of cvsid fit --population)");

  std::vector<std::string> names = job.beta_names, terms;  // as /population/theta_names and theta_term
  names.insert(names.end(), job.shared_names.begin(), job.shared_names.end());
  for (std::size_t j = 0; j < covariates.n_random(); ++j) {
    terms.emplace_back("intercept");
    for (const auto& t : covariates.terms(j)) terms.push_back(t.formula.text());
  }
  terms.resize(names.size(), "log value");
  std::string diff = first_difference(f.read_strings(g + "/random_names"), job.random_names, "random parameter");
  if (diff.empty()) diff = first_difference(f.read_strings(g + "/theta_names"), names, "population parameter");
  if (diff.empty()) diff = first_difference(f.read_strings(g + "/theta_term"), terms, "term");
  if (!diff.empty())
    throw InputError(where + diff + " (--random, --fixed and --covariates must be the fitted model's; a column "
                     "centred at its median is centred at this cohort's: write the fit's centre as a formula)");
  const std::string structure = f.read_attr_string(g, "omega_structure");
  if ((structure == "diagonal") != job.omega_block.empty())
    throw InputError(where + "the file's Omega is " + structure + ", --omega here is " +
                     (job.omega_block.empty() ? "diagonal" : "not diagonal"));

  const std::vector<double> theta = f.read_doubles(g + "/theta").data;
  const std::size_t B = job.beta_names.size(), R = job.random_names.size();
  PopulationCheckpoint c;
  c.beta.assign(theta.begin(), theta.begin() + static_cast<std::ptrdiff_t>(B));
  c.phi.assign(theta.begin() + static_cast<std::ptrdiff_t>(B), theta.end());
  c.omega = f.read_doubles(g + "/omega").data;
  if (structure != "diagonal") c.omega_corr = f.read_doubles(g + "/omega_correlation").data;
  c.sigma = f.read_doubles(g + "/sigma_mmHg").data.at(0);
  for (double v : theta)
    if (!std::isfinite(v)) throw InputError(where + "a population value is not finite (" + std::to_string(v) + ")");
  c.eta.assign(n_patients * R, 0.0);  // the modes start at the typical values
  c.finished = true;                  // no outer iteration: the modes and the outputs only
  c.converged = f.read_attr_int(g, "converged") == 1;
  c.message = "population values of " + path + " (not fitted to this cohort)";
  return c;
}

}  // namespace cvsid::fitting
