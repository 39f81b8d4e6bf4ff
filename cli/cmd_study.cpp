// `cvsid study --config study.toml --out study.h5 [--resume] [--batch N]`: a parameter study
// (studies/study.hpp) written as /study (results/study_io.hpp, docs/schema.md) by the study
// runner (studies/study_runner.hpp, which documents batches, resume and ranks); this file parses
// the options and wires MPI (cli/mpi_session.hpp).
//
// MPI (built with CVSID_WITH_MPI): when launched by mpirun/srun (OMPI_COMM_WORLD_SIZE, PMIX_RANK or
// PMI_RANK in the environment) the process initialises MPI; otherwise it never touches MPI, so
// the binary runs on a machine without an MPI launcher. A failing rank aborts all of them.
#include <cstdio>
#include <memory>

#include "cli/commands.hpp"
#include "cli/mpi_session.hpp"
#include "cli/signals.hpp"
#include "base/error.hpp"
#include "studies/study_runner.hpp"

namespace cvsid::cli {

namespace {

// The MPI processes as the study runner sees them.
class MpiRanks final : public studies::Ranks {
 public:
  explicit MpiRanks(const MpiSession& mpi) : mpi_(mpi) {}
  int rank() const override { return mpi_.rank(); }
  int size() const override { return mpi_.size(); }
  void barrier() const override { mpi_.barrier(); }

 private:
  const MpiSession& mpi_;
};

}  // namespace

void add_study(CLI::App& app, Common& common) {
  auto a = std::make_shared<studies::StudyRun>();
  auto* sub = app.add_subcommand("study",
                                 "parameter study: grid / LHS / Sobol (Saltelli) / Morris design over model parameters, "
                                 "age and sex; outputs, Sobol and Morris indices (writes /study)");
  sub->add_option("--config", a->config, "study configuration (TOML; see studies/README.md and studies/examples/)")->required();
  sub->add_option("--out", a->out, "output HDF5 file, written as OUT.part and renamed onto OUT when complete (under mpirun: rank files OUT.rank<k>, merged into OUT)")->required();
  sub->add_flag("--resume", a->resume, "continue an interrupted study (OUT.part, or OUT itself): compute only the missing rows");
  sub->add_flag("--force", a->force, "replace --out even if it is not a results file of this command");
  add_max_output(sub, a->max_output_gb, "study");
  sub->add_option("--batch", a->batch, "samples per committed batch (default: a tenth of the study, within 1-16 x SIMD lanes x threads; changes no result)")
      ->check(CLI::Range(std::size_t{1}, std::size_t{100000000}));
  sub->callback([a, &common] {
    MpiSession mpi;
    try {
      studies::StudyRun run = *a;
      run.threads = common.threads;
      run.engine_version = CVSID_VERSION;
      run.command_line = common.command_line;
      run.progress = [](const std::string& line) { std::fprintf(stderr, "cvsid study: %s\n", line.c_str()); };
      const SignalGuard on_signal(resume_on_signal("cvsid study", a->out, common.command_line));
      studies::run_study(run, MpiRanks(mpi));
    } catch (const std::exception& e) {
      if (mpi.size() <= 1) throw;  // main prints it and sets the exit code
      std::fprintf(stderr, "cvsid: error: rank %d: %s\n", mpi.rank(), e.what());
      mpi.abort(dynamic_cast<const InputError*>(&e) ? 2 : 3);
    }
  });
}

}  // namespace cvsid::cli
