// Running a parameter study (studies/study.hpp) into its results file, /study of docs/schema.md
// (`cvsid study`; cli/cmd_study.cpp only parses the options and wires MPI).
//
// Rows are computed in batches of `batch` samples across `threads` threads; after each batch the
// rows are committed (outputs flushed, then status flushed: results/study_io.hpp) and a progress
// line is reported. Rows go to OUT.part, which is renamed onto OUT when the study is complete
// (results/output_file.hpp: lock, --force rule, OUT may not be the config).
//
// Resume: with `resume`, OUT.part (or a finished OUT) is reopened after checking that it holds
// this study (same resolved configuration, names and samples), and only the rows whose status is
// still "not run" are computed; committed rows are kept as they are on disk.
//
// Ranks (MPI, cli/mpi_session.hpp; one process: SingleProcess): rank k of n computes the samples
// i = k, k + n, k + 2n, ... (round robin: neighbouring samples — e.g. ages of a grid — have
// similar cost, so every rank gets a fair share) into its own file OUT.rank<k> with the full
// /study layout, crash-safe and resumable on its own. At the end rank 0 merges the rank files
// into OUT in sample order, computes the indices from the merged outputs and deletes the rank
// files. Why per-rank files rather than parallel HDF5: Debian's default libhdf5-dev (which
// results/ links) is the serial build; parallel HDF5 would need the MPI flavour of the library
// for every target, and collective writes would make each rank's commit wait for all others —
// with independent files a killed or slow rank costs only its own rows. The merge moves M x Q
// doubles, which is nothing next to the simulations. Resume under ranks needs the same rank
// count (the rank files record it). The ranks only meet in barrier(): the lead checks OUT before
// any rank touches a file, and merges after every rank has closed its file.
//
// Guarantees: the file's /study datasets are the same bit for bit for any thread count, batch
// size, rank count or resume point (studies/study.hpp, bit-identity). A study whose every sample
// failed still writes its file and then throws InputError (exit 2).
#pragma once
#include <cstddef>
#include <functional>
#include <string>

#include "base/limits.hpp"

namespace cvsid::studies {

// The processes of one run. barrier() returns when every rank has called it.
class Ranks {
 public:
  virtual ~Ranks() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  virtual void barrier() const = 0;
};

class SingleProcess final : public Ranks {
 public:
  int rank() const override { return 0; }
  int size() const override { return 1; }
  void barrier() const override {}
};

struct StudyRun {
  std::string config, out;             // --config, --out
  bool resume = false, force = false;  // --resume, --force
  std::size_t batch = 0;               // samples per committed batch; 0: default_batch_size
  double max_output_gb = limits::kDefaultMaxOutputGB;
  int threads = 1;
  std::string engine_version, command_line;  // root attributes of the file
  std::function<void(const std::string&)> progress;  // one-line reports of rank 0 (empty: none)
};

struct StudySummary {
  std::size_t samples = 0;   // M
  std::size_t resumed = 0;   // rows of this rank already committed when the run started
  std::size_t computed = 0;  // rows this rank computed in this run
  std::size_t failed = 0;    // rank 0: samples whose status is not Ok
};

// Throws InputError for a bad configuration or --out, LibraryError for a failing write.
StudySummary run_study(const StudyRun& run, const Ranks& ranks = SingleProcess{});

}  // namespace cvsid::studies
