// The /study group of docs/schema.md: a parameter study (studies/study.hpp) written so that a
// killed run keeps every committed row and `cvsid study --resume` can continue it.
//
// Layout (M samples, P factors, Q outputs):
//   /study/param_names (P) str, /study/output_names (Q) str
//   /study/samples (M, P)   float64 row dataset, written whole by create_study (the design is
//                            known before any simulation)
//   /study/outputs (M, Q)   float64 row dataset, NaN until the row is computed
//   /study/status  (M)      int64 row dataset, RowStatus::NotRun (-1) until the row is
//                            computed, then its status code: the commit marker of the row
//   attributes of /study: model, design, protocol (str), N, r, levels, seed (int64)
//   written by write_study_analysis at the end:
//   /study/sobol/{S1, ST, S1_conf, ST_conf} (P, Q)       Saltelli designs
//   /study/morris/{mu_star, mu, sigma} (P, Q)            Morris designs
//   /study/covariates/{age (M), sex (M) str, <param> (M)} with [covariates]: age, sex and the
//                                                        values the covariate model set
// All datasets have their final extent from create_study on, so later writes change raw data
// only, never the file's metadata layout. write_study_rows writes the outputs, flushes, then
// writes the status and flushes: a row whose status is >= 0 on disk had its outputs flushed first
// (results/h5file.hpp, crash safety). Not thread-safe (results::File).
#pragma once
#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "core/status.hpp"
#include "results/h5file.hpp"

namespace cvsid::results {

struct StudyLayout {
  std::vector<std::string> param_names, output_names;
  std::vector<double> samples;  // (M, P) factor values
  std::string model, design, protocol;
  std::int64_t N = 0, r = 0, levels = 0, seed = 0;
  std::size_t M() const { return param_names.empty() ? 0 : samples.size() / param_names.size(); }
};

// Creates /study in `f` (see above) and flushes.
void create_study(File& f, const StudyLayout& l);

struct StudyProgress {
  std::vector<double> outputs;       // (M, Q)
  std::vector<RowStatus> status;  // (M); NotRun: not computed
  std::size_t done() const;       // rows computed
};
// Reads an existing /study and checks it belongs to `l` (same names and bitwise the same samples);
// InputError naming the file and what differs otherwise.
StudyProgress read_study_progress(const File& f, const StudyLayout& l);

// Writes computed rows: rows[k] (ascending) gets outputs[k Q ...] and status[k]. Outputs are
// written and flushed before the status (the commit marker), which is then flushed.
void write_study_rows(File& f, std::span<const std::size_t> rows, std::span<const double> outputs,
                      std::span<const RowStatus> status, std::size_t Q);

// The end-of-study datasets in plain types (cli/cmd_study.cpp fills them from studies::Analysis).
struct StudyAnalysis {
  std::vector<std::pair<std::string, std::vector<double>>> indices;  // "sobol/S1", "morris/mu", ... (P, Q)
  std::vector<double> age;                                           // (M) with [covariates], else empty
  std::vector<std::string> sex;                                      // (M)
  std::vector<std::string> covariate_params;
  std::vector<std::vector<double>> covariate_values;                 // per covariate_params: (M)
};
// Writes them below /study in the order given; P factors, Q outputs.
void write_study_analysis(File& f, const StudyAnalysis& a, std::size_t P, std::size_t Q);

}  // namespace cvsid::results
