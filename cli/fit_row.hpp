// Wiring between fitting/ and results/: a patient's fitting::FitResult as the plain /fit row
// results/fit_io.hpp writes (results/ takes plain types only). Header-only: cli/cmd_fit.cpp and
// the cohort tests commit through it.
#pragma once
#include <cmath>
#include <limits>
#include <utility>

#include "fitting/fit.hpp"
#include "results/fit_io.hpp"

namespace cvsid::cli {

inline results::FitRow fit_row(fitting::FitResult&& r) {
  results::FitRow w;
  const fitting::FitSummary& s = r.summary;
  w.status = s.status;
  w.estimate = std::move(r.estimate), w.std_error = std::move(r.std_error);
  w.ci95_low = std::move(r.ci95_low), w.ci95_high = std::move(r.ci95_high);
  w.covariance = std::move(r.covariance), w.correlation = std::move(r.correlation);
  w.identifiable = std::move(r.identifiable);
  // A patient without a usable solution has no cost: NaN rather than a meaningless number.
  const bool failed = s.status == FitStatus::Failed && !s.usable;
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  w.cost = failed ? kNaN : s.cost, w.rmse_mmHg = failed ? kNaN : s.rmse_mmHg, w.wall_s = s.wall_s;
  w.iterations = s.iterations, w.simulations = s.simulations;
  w.profile_value = std::move(r.profile_value), w.profile_chi2 = std::move(r.profile_chi2);
  for (fitting::StartRecord& st : r.starts)
    w.starts.push_back({std::move(st.start), std::move(st.end), st.cost, st.iterations, st.status});
  w.time_s = std::move(r.data.time_s), w.sbp_data = std::move(r.data.sbp), w.dbp_data = std::move(r.data.dbp);
  w.sbp_model = std::move(r.sbp_model), w.dbp_model = std::move(r.dbp_model);
  w.message = s.message;
  return w;
}

}  // namespace cvsid::cli
