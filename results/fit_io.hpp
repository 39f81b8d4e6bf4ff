// The /fit group of docs/schema.md, written one patient at a time so that a killed cohort fit
// keeps every committed patient and `cvsid fit --resume` can continue it (the /study scheme,
// results/study_io.hpp).
//
// Layout (N patients, P free parameters, K profile points, S starts per patient):
//   /fit/param_names (P), patient_id (N), age (N), sex (N), data_hash (N): written whole by
//        create_fit (the cohort is known before any fit)
//   row datasets with their final extent from create_fit on, NaN / 0 until the row is committed:
//        estimate, std_error, ci95_low, ci95_high (N,P), covariance, correlation (N,P,P),
//        identifiable (N,P) int, cost, rmse_mmHg, iterations, n_simulations, wall_s (N),
//        profiles/<param>/{value, chi2} (N,K) and threshold (1) when profiles,
//        starts/{patient_index (N*S) int, start, end (N*S,P), cost (N*S), iterations (N*S) int,
//        status (N*S) int (-1: not run)}, rows i*S .. i*S+S-1 for patient i
//   /fit/status (N) int: -1 until patient i is committed, then its status (0/1/2): the commit
//        marker of the row
//   traces/<patient_id>/{time_s, sbp_model, dbp_model, sbp_data, dbp_data}, attribute message:
//        written by the patient's commit
//   /fit/message (N) str: written by finish_fit from the traces' message attributes
//   attributes of /fit: model, site, settings_hash; integrator; envelope_tol (envelope only)
// commit_fit_patient writes everything of the patient, flushes, then writes its status and
// flushes: a row whose status is >= 0 on disk had all its data flushed first (results/h5file.hpp,
// crash safety). Not thread-safe (results::File): call from one thread.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "core/vocabulary.hpp"
#include "results/h5file.hpp"

namespace cvsid::results {

struct FitLayout {
  std::string model, site, settings_hash;  // attributes of /fit
  std::string integrator;                  // attribute of /fit when set: lanes | envelope | cvodes
  double envelope_tol = NAN;               // attribute of /fit when not NaN (--integrator envelope)
  std::vector<std::string> param_names;    // (P)
  std::vector<std::string> patient_id;     // (N)
  std::vector<double> age;                 // (N) years
  std::vector<std::string> sex;            // (N) "M" / "F"
  std::vector<std::string> data_hash;      // (N) content hash of the patient's data files
  std::size_t profile_points = 0;          // K values per profile; 0: no profiles
  std::size_t starts = 1;                  // S rows of /fit/starts per patient
  std::size_t N() const { return patient_id.size(); }
};

// One patient's row of /fit in plain types (the fit's result as a table, as BatchTable is the
// batch's; cli/cmd_fit.cpp fills it from fitting::FitResult). Vectors shorter than the layout's
// P, P*P, K or the trace length are padded with NaN (a failed patient's).
struct FitRow {
  FitStatus status = FitStatus::Failed;
  std::vector<double> estimate, std_error, ci95_low, ci95_high;  // (P)
  std::vector<double> covariance, correlation;                   // (P, P)
  std::vector<int> identifiable;                                 // (P) 1 / 0
  double cost = 0, rmse_mmHg = 0, wall_s = 0;                    // cost, rmse NaN: no usable solution
  std::int64_t iterations = 0, simulations = 0;
  std::vector<std::vector<double>> profile_value, profile_chi2;  // (P) x (K)
  struct Start {
    std::vector<double> start, end;  // (P)
    double cost = 0;
    std::int64_t iterations = 0;
    FitStatus status = FitStatus::Failed;
  };
  std::vector<Start> starts;                                     // (S)
  std::vector<double> time_s, sbp_data, dbp_data, sbp_model, dbp_model;  // the trace
  std::string message;
};

// Creates /fit in `f` (see above) and flushes.
void create_fit(File& f, const FitLayout& l);
// The status column of an existing /fit (-1: not committed), after checking it belongs to `l`
// (same param_names, patient_id, profile and start shapes); InputError naming the file and what
// differs otherwise.
std::vector<std::int64_t> read_fit_status(const File& f, const FitLayout& l);
// The data_hash column of an existing /fit (empty if the file has none).
std::vector<std::string> read_fit_data_hash(const File& f);
// Commits patient i (see above).
void commit_fit_patient(File& f, const FitLayout& l, std::size_t i, const FitRow& r);
// Writes /fit/message from the committed patients' messages ("" for any not committed) and flushes.
void finish_fit(File& f, const FitLayout& l);

// The in-progress name of an output: "<out>.part" beside it (results::Output writes and
// publishes it; this names it for messages before the Output exists, e.g. on MPI ranks > 0).
std::string part_path(const std::string& out);

}  // namespace cvsid::results
