// Diagnostics of a population fit (fitting/population.hpp), as NLME users expect them
// (NONMEM/PsN, Monolix, nlmixr2): goodness of fit per reading, shrinkage, relative standard
// errors and the covariance's condition number, a visual predictive check (VPC) and a
// case-resampling bootstrap. fitting/README.md, "Population diagnostics", has the definitions.
//
// Everything here works on the public result of fit_population and on the patients' models
// (PopulationPatient::make, PatientModel::eval/describe): the individual prediction at the
// mode, IPRED = data + r(X beta + eta_hat, phi), the random columns A of the Jacobian there,
// and simulations at any other eta. Patients are evaluated on `threads` worker threads and,
// with a PopulationComm, split over processes (patient i on rank i % size); every process
// receives every patient's record (bit-exact) and returns the same diagnostics.
//
// Random numbers: patient i of VPC replicate k draws from its own stream, seeded by
// (seed, i, k) (std::seed_seq), and bootstrap replicate b resamples from the stream
// (seed, b): the numbers do not depend on the thread or rank count, nor on a resume point.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "fitting/population.hpp"

namespace cvsid::fitting {

// The random-effect covariance Omega (R x R, row-major) of a result. Sampling and CWRES take a
// general (correlated) Omega; this is its only reader of the result's variance fields.
std::vector<double> omega_matrix(const PopulationResult& r);

// eta shrinkage, sd form 1 - sd(eta_hat)/omega (sample sd, n - 1; NONMEM's ETASHRSD), of the
// column j of the modes etas (n x R, row-major) against the sd omega; NaN for n < 2.
double eta_shrinkage(const std::vector<double>& etas, std::size_t R, std::size_t j, double omega);
// epsilon shrinkage 1 - sd(IWRES) (sample sd; NONMEM's EPSSHRSD); NaN entries are skipped.
double epsilon_shrinkage(const std::vector<double>& iwres);
// Percentile q in [0, 100] of v with linear interpolation between order statistics (numpy's
// default, Hyndman-Fan type 7); NaN entries skipped; NaN when none is left.
double percentile(std::vector<double> v, double q);
// The condition number (largest / smallest eigenvalue) of the correlation matrix of cov
// (n x n, row-major); rows with a NaN or non-positive variance are left out. NaN if none.
double correlation_condition_number(const std::vector<double>& cov, std::size_t n);

// How readings are grouped into VPC bins (within each stratum and reading kind).
enum class VpcBinning {
  reading,  // the k-th distinct reading time of each patient (UCI: rest, peak)
  time,     // equal-count bins of the pooled reading times (time_bins of them)
};

struct DiagnosticsOptions {
  int vpc_replicates = 0;         // 0: no VPC
  std::uint64_t seed = 1;
  VpcBinning binning = VpcBinning::reading;
  int time_bins = 6;              // VpcBinning::time
  std::vector<std::string> strata;  // (N) a label per patient; empty: one stratum "all"
  std::string strata_name;        // what the labels are (a manifest column), for the file
  // Simulated individual log values are kept within psi_lo..psi_hi (R each; the fit's range).
  std::vector<double> psi_lo, psi_hi;
  int threads = 1;
  PopulationComm* comm = nullptr;
  // Throws InputError naming the field, its value and the rule (N patients, R random effects).
  void validate(std::size_t N, std::size_t R) const;
};

// One VPC bin: readings of one stratum and kind at one stage or time bin.
struct VpcBin {
  std::string stratum, kind;       // kind: SBP / DBP
  int stage = 0;                   // 0-based reading stage or time bin
  double time_lo = 0, time_hi = 0, time_median = 0;  // s, of the observed readings in it
  int n_obs = 0;
  double observed[3] = {0, 0, 0};  // 5th, 50th, 95th percentile of the observed readings (mmHg)
  // per percentile (5, 50, 95): 2.5th, 50th and 97.5th percentile over the replicates of the
  // simulated readings' percentile (the 95 % band), mmHg
  double sim_low[3] = {0, 0, 0}, sim_median[3] = {0, 0, 0}, sim_high[3] = {0, 0, 0};
  double inside90 = 0;             // fraction of observed readings within [sim_median[0], sim_median[2]]
  std::vector<double> replicate;   // (K x 3) every replicate's 5th/50th/95th percentile
};

struct PopulationDiagnostics {
  // Per reading (M), patient by patient in result order (as PopulationTable's readings).
  std::vector<double> pred_sim;    // mmHg, f(X beta, eta = 0): the model at the typical values (NONMEM PRED)
  std::vector<double> cwres;       // FOCE conditional weighted residuals (observed - prediction)
  std::vector<double> iwres;       // (observed - IPRED) / sigma
  std::vector<std::int64_t> vpc_bin;  // bin index of each reading; -1 without a VPC or if excluded
  // Per patient (N): "" or why the patient has no diagnostics.
  std::vector<std::string> message;
  // Shrinkage and precision.
  std::vector<double> eta_shrinkage_sd, eta_shrinkage_var;  // (R): 1 - sd/omega, 1 - var/omega^2
  double eps_shrinkage = 0;
  std::vector<double> theta_rse;   // (B + F) see fitting/README.md
  std::vector<double> omega_rse;   // (R) omega_se / omega
  double sigma_rse = 0;            // sigma_se / sigma; 0 when sigma was known
  double condition_number = 0;     // of the correlation matrix of (beta, phi)
  // VPC
  std::vector<VpcBin> vpc;
  double vpc_coverage90 = 0;       // fraction of all observed readings within their bin's 90 % interval
  int vpc_replicates = 0;
  long simulations = 0;
};

// Goodness of fit, shrinkage, precision and (opt.vpc_replicates > 0) the VPC of result r, the
// fit of `patients` with random-effect bounds opt.psi_lo/psi_hi. Patients the fit excluded, and
// patients whose model fails here, get NaN and a message; the others are unaffected.
PopulationDiagnostics diagnose_population(const std::vector<PopulationPatient>& patients, const PopulationResult& r,
                                          const DiagnosticsOptions& opt);

// Case-resampling bootstrap: replicate b refits the population on N patients drawn with
// replacement from those the fit used (stream (seed, b)), starting from the estimates. Each
// replicate is an independent job: process p runs replicates b = p, p + size, ... (its
// `threads` on the patients of that fit), then all processes exchange them.
struct BootstrapReplicate {
  int index = 0;
  std::vector<std::int64_t> sample;  // (N) patient indices
  bool converged = false;
  std::string message;
  std::vector<double> estimate;      // (B + F + R [+ 1]): beta, phi, omega, sigma (if estimated)
  double m2ll = 0;
};

struct BootstrapOptions {
  int replicates = 0;
  std::uint64_t seed = 1;
  int threads = 1;
  PopulationComm* comm = nullptr;
  // Replicates already done (a resume: rank 0's are used on every process); not rerun.
  std::vector<BootstrapReplicate> done;
  // Called on rank 0 for every newly finished replicate, in index order (e.g. to checkpoint it).
  std::function<void(const BootstrapReplicate&)> on_replicate;
  void validate() const;
};

// The estimate vector's labels: beta names, shared names, "omega:NAME", "sigma" (if estimated).
std::vector<std::string> bootstrap_param_names(const PopulationOptions& fit);
// The estimate vector of a result in that order.
std::vector<double> estimate_vector(const PopulationResult& r, bool sigma_known);

// Every replicate (done and new), in index order. fit: the options of the fit r came from (its
// starts are replaced by r's estimates; its checkpoint callbacks are not used).
std::vector<BootstrapReplicate> bootstrap_population(const std::vector<PopulationPatient>& patients,
                                                     const PopulationOptions& fit, const PopulationResult& r,
                                                     const BootstrapOptions& opt);

// Percentile intervals of the bootstrap: over the converged replicates, per parameter the 2.5th,
// 50th and 97.5th percentile; n_used the replicates counted.
struct BootstrapSummary {
  std::vector<double> low, median, high;
  int n_used = 0;
};
BootstrapSummary summarise_bootstrap(const std::vector<BootstrapReplicate>& reps, std::size_t n_params);

}  // namespace cvsid::fitting
