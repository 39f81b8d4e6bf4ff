// `cvsid study --config study.toml --out study.h5 [--resume] [--batch N]`: a parameter study
// (studies/study.hpp) written as /study (results/study_io.hpp, docs/schema.md).
//
// Rows are computed in batches of --batch samples across --threads threads; after each batch the
// rows are committed (outputs flushed, then status flushed) and a progress line goes to stderr.
// Rows go to OUT.part, which is renamed onto OUT when the study is complete (results/output_file.hpp:
// lock, --force rule, --out may not be the config). --resume reopens OUT.part (or a finished OUT),
// checks that it holds this study (same resolved configuration, names and samples), and computes
// only the rows whose status is still "not run".
//
// MPI (built with CVSID_WITH_MPI): when launched by mpirun/srun (OMPI_COMM_WORLD_SIZE, PMIX_RANK or
// PMI_RANK in the environment) the process initialises MPI; otherwise it never touches MPI, so
// the binary runs on a machine without an MPI launcher. Rank k of n computes the samples
// i = k, k + n, k + 2n, ... (round robin: neighbouring samples — e.g. ages of a grid — have
// similar cost, so every rank gets a fair share) into its own file OUT.rank<k> with the full
// /study layout, crash-safe and resumable on its own. At the end rank 0 merges the rank files
// into OUT in sample order, computes the indices from the merged outputs and deletes the rank
// files. Why per-rank files rather than parallel HDF5: Debian's default libhdf5-dev (which
// results/ links) is the serial build; parallel HDF5 would need the MPI flavour of the library
// for every target, and collective writes would make each rank's commit wait for all others —
// with independent files a killed or slow rank costs only its own rows. The merge moves M x Q
// doubles, which is nothing next to the simulations. Resume under MPI needs the same rank count
// (the rank files record it).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <optional>

#include "cli/commands.hpp"
#include "cli/study_table.hpp"
#include "cli/mpi_session.hpp"
#include "core/error.hpp"
#include "core/limits.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"
#include "results/study_io.hpp"
#include "studies/study.hpp"

namespace cvsid::cli {

namespace {

struct StudyArgs {
  std::string config, out;
  bool resume = false, force = false;
  long batch = 0;
  double max_output_gb = limits::kDefaultMaxOutputGB;
};

std::string duration(double s) {
  if (!std::isfinite(s)) return "?";
  char b[32];
  const long t = std::lround(s);
  if (t >= 3600) std::snprintf(b, sizeof b, "%ldh%02ldm", t / 3600, t / 60 % 60);
  else if (t >= 60) std::snprintf(b, sizeof b, "%ldm%02lds", t / 60, t % 60);
  else std::snprintf(b, sizeof b, "%lds", t);
  return b;
}

// Opens `path` to continue it (checking it holds this study), or creates it.
results::File open_or_create(const std::string& path, bool resume, const studies::StudyConfig& c,
                             const results::StudyLayout& l, const results::RootInfo& info, int mpi_size,
                             results::StudyProgress& p) {
  if (resume && std::filesystem::exists(path)) {
    results::File f = results::File::open(path, results::Mode::ReadWrite);
    if (f.read_root_info().config != c.resolved)
      throw InputError(path + ": --resume: the file was written by a different configuration than " + c.source +
                       " (compare its `config` attribute; rerun without --resume to start over)");
    const std::int64_t ranks = f.has_attr("/study", "mpi_size") ? f.read_attr_int("/study", "mpi_size") : 1;
    if (ranks != mpi_size)
      throw InputError(path + ": --resume: written by " + std::to_string(ranks) + " MPI rank(s), now " +
                       std::to_string(mpi_size) + " (resume with the same rank count)");
    p = results::read_study_progress(f, l);
    return f;
  }
  results::File f = results::File::create(path, info);
  results::create_study(f, l);
  if (mpi_size > 1) f.write_attr_int("/study", "mpi_size", mpi_size);
  f.flush();
  p.outputs.assign(l.M() * l.output_names.size(), NAN);
  p.status.assign(l.M(), RowStatus::NotRun);
  return f;
}

void run_study(const StudyArgs& a, const Common& common, const MpiSession& mpi) {
  const studies::StudyConfig cfg = studies::read_study_config(a.config);
  {  // the study's tables before they exist: design unit + values + stored samples (3 x P), outputs (Q), status
    const double M = studies::design_rows(cfg.design, cfg.factors);
    const double P = static_cast<double>(cfg.factors.size()), Q = static_cast<double>(studies::output_names(cfg).size());
    limits::check_bytes(8.0 * M * (3 * P + Q + 1), a.max_output_gb * 1e9, a.config + ": design",
                        std::to_string(static_cast<long long>(M)) + " samples x (3 x " + std::to_string(cfg.factors.size()) +
                            " factors + " + std::to_string(static_cast<long long>(Q)) + " outputs + status) doubles",
                        "--max-output", "lower the design's N, r or levels");
  }
  studies::Design design;
  try {
    design = studies::make_design(cfg.design, cfg.factors);
  } catch (const std::invalid_argument& e) {
    throw InputError(a.config + ": design: " + e.what());
  }
  const results::StudyLayout layout = layout_of(cfg, design);
  const results::RootInfo info{CVSID_VERSION, common.command_line, cfg.resolved, {}};
  const std::size_t M = design.M, Q = layout.output_names.size();
  const int rank = mpi.rank(), size = mpi.size();
  const bool lead = rank == 0;
  // One process writes OUT.part (renamed onto OUT when the study is complete); under MPI each
  // rank writes OUT.rank<k> and rank 0 merges them into OUT. The lead takes the lock and checks
  // --out before any rank touches a file (a refusal aborts every rank at the barrier).
  std::optional<results::Output> output;
  if (lead)
    output.emplace(results::OutputSpec{a.out, std::string(results::schema::kStudy), {a.config}, a.force,
                                       size > 1 ? results::OutputSpec::Kind::Whole : results::OutputSpec::Kind::Incremental});
  mpi.barrier();
  const std::string path = size > 1 ? a.out + ".rank" + std::to_string(rank) : output->temp();
  const bool copied = size == 1 && a.resume && !output->has_part() && std::filesystem::exists(output->target());
  if (copied) std::filesystem::copy_file(output->target(), path);  // a finished study: only the indices are recomputed

  // An unwritable --out fails here, before any simulation.
  results::StudyProgress prog;
  const bool fresh = !a.resume || !std::filesystem::exists(path);
  if (a.resume && fresh && lead && (size == 1 || !std::filesystem::exists(a.out)))
    std::fprintf(stderr, "cvsid study: --resume: no %s yet, starting the study\n", path.c_str());
  results::File f = [&] {
    try {
      return open_or_create(path, a.resume, cfg, layout, info, size, prog);
    } catch (...) {
      if (copied) std::filesystem::remove(path);  // the copy of a refused --out is not a run to resume
      throw;
    }
  }();
  if (size > 1 && fresh && a.resume && std::filesystem::exists(a.out)) {
    // A rank file is gone (deleted after an earlier merge): take this rank's rows from --out.
    const results::File g = results::File::open(a.out, results::Mode::ReadOnly);
    if (g.read_root_info().config != cfg.resolved)
      throw InputError(a.out + ": --resume: the file was written by a different configuration than " + cfg.source);
    const results::StudyProgress old = results::read_study_progress(g, layout);
    std::vector<std::size_t> rows;
    std::vector<double> o;
    std::vector<RowStatus> s;
    for (std::size_t i = static_cast<std::size_t>(rank); i < M; i += static_cast<std::size_t>(size))
      if (computed(old.status[i])) {
        rows.push_back(i);
        s.push_back(old.status[i]);
        o.insert(o.end(), &old.outputs[i * Q], &old.outputs[i * Q] + Q);
        std::copy_n(&old.outputs[i * Q], Q, &prog.outputs[i * Q]);
        prog.status[i] = old.status[i];
      }
    results::write_study_rows(f, rows, o, s, Q);
  }
  std::vector<std::size_t> pending;
  for (std::size_t i = static_cast<std::size_t>(rank); i < M; i += static_cast<std::size_t>(size))
    if (!computed(prog.status[i])) pending.push_back(i);
  const std::size_t mine = (M + static_cast<std::size_t>(size - rank) - 1) / static_cast<std::size_t>(size);
  const std::size_t already = mine - pending.size();
  if (lead)
    std::fprintf(stderr, "cvsid study: %s design, %zu samples x %zu outputs%s, %d thread(s)%s%s\n", layout.design.c_str(), M, Q,
                 size > 1 ? (", " + std::to_string(size) + " MPI ranks").c_str() : "", common.threads,
                 a.resume ? (", resuming: " + std::to_string(already) + " done").c_str() : "",
                 size > 1 ? " (progress of rank 0)" : "");

  const std::size_t B = a.batch > 0 ? static_cast<std::size_t>(a.batch) : studies::default_batch_size(cfg, common.threads, pending.size());
  const auto start = std::chrono::steady_clock::now();
  auto last_print = start - std::chrono::hours(1);
  std::vector<double> out;
  std::vector<RowStatus> st;
  for (std::size_t b = 0; b < pending.size(); b += B) {
    const std::span<const std::size_t> rows(pending.data() + b, std::min(B, pending.size() - b));
    out.assign(rows.size() * Q, NAN);
    st.assign(rows.size(), RowStatus::NotRun);
    studies::evaluate_samples(cfg, design, rows, common.threads, out, st);
    results::write_study_rows(f, rows, out, st, Q);
    for (std::size_t k = 0; k < rows.size(); ++k) {
      std::copy_n(&out[k * Q], Q, &prog.outputs[rows[k] * Q]);
      prog.status[rows[k]] = st[k];
    }
    const auto now = std::chrono::steady_clock::now();
    const std::size_t done_now = b + rows.size();
    if (lead && (now - last_print >= std::chrono::seconds(1) || done_now == pending.size())) {
      last_print = now;
      const double el = std::chrono::duration<double>(now - start).count();
      const double rate = done_now / el;
      std::fprintf(stderr, "cvsid study: %zu/%zu samples (%.1f%%), %.3g samples/s, elapsed %s, ETA %s\n", already + done_now, mine,
                   100.0 * static_cast<double>(already + done_now) / static_cast<double>(mine), rate, duration(el).c_str(),
                   duration(static_cast<double>(pending.size() - done_now) / rate).c_str());
    }
  }

  if (size > 1) {  // merge the rank files into --out, in sample order
    f.close();
    mpi.barrier();
    if (lead) {
      results::StudyProgress all;
      all.outputs.assign(M * Q, NAN);
      all.status.assign(M, RowStatus::NotRun);
      for (int k = 0; k < size; ++k) {
        const std::string rp = a.out + ".rank" + std::to_string(k);
        const results::StudyProgress p = results::read_study_progress(results::File::open(rp, results::Mode::ReadOnly), layout);
        for (std::size_t i = static_cast<std::size_t>(k); i < M; i += static_cast<std::size_t>(size)) {
          std::copy_n(&p.outputs[i * Q], Q, &all.outputs[i * Q]);
          all.status[i] = p.status[i];
        }
      }
      f = output->create(info);
      results::create_study(f, layout);
      std::vector<std::size_t> rows(M);
      for (std::size_t i = 0; i < M; ++i) rows[i] = i;
      results::write_study_rows(f, rows, all.outputs, all.status, Q);
      prog = std::move(all);
    }
  }
  if (lead) {
    results::write_study_analysis(f, analysis_table(studies::analyze(cfg, design, prog.outputs)), layout.param_names.size(), Q);
    output->commit(f);
    std::size_t failed = 0;
    for (RowStatus s : prog.status) failed += s != RowStatus::Ok;
    std::fprintf(stderr, "cvsid study: %zu samples (%zu failed) -> %s\n", M, failed, a.out.c_str());
  }
  mpi.barrier();
  if (size > 1 && lead)
    for (int k = 0; k < size; ++k) std::filesystem::remove(a.out + ".rank" + std::to_string(k));
  if (lead && M > 0 && std::none_of(prog.status.begin(), prog.status.end(), [](RowStatus s) { return s == RowStatus::Ok; }))
    throw InputError("all " + std::to_string(M) + " samples failed (statuses in " + a.out + "; see docs/limits.md)");
}

}  // namespace

void add_study(CLI::App& app, Common& common) {
  auto a = std::make_shared<StudyArgs>();
  auto* sub = app.add_subcommand("study",
                                 "parameter study: grid / LHS / Sobol (Saltelli) / Morris design over model parameters, "
                                 "age and sex; outputs, Sobol and Morris indices (writes /study)");
  sub->add_option("--config", a->config, "study configuration (TOML; see studies/README.md and studies/examples/)")->required();
  sub->add_option("--out", a->out, "output HDF5 file, written as OUT.part and renamed onto OUT when complete (under mpirun: rank files OUT.rank<k>, merged into OUT)")->required();
  sub->add_flag("--resume", a->resume, "continue an interrupted study (OUT.part, or OUT itself): compute only the missing rows");
  sub->add_flag("--force", a->force, "replace --out even if it is not a results file of this command");
  sub->add_option("--max-output", a->max_output_gb,
                  "refuse a study whose tables would exceed this many GB (estimated before it starts; default 4)")
      ->check(CLI::PositiveNumber);
  sub->add_option("--batch", a->batch, "samples per committed batch (default: a tenth of the study, within 1-16 x SIMD lanes x threads; changes no result)")
      ->check(CLI::Range(1L, 100000000L));
  sub->callback([a, &common] {
    MpiSession mpi;
    try {
      run_study(*a, common, mpi);
    } catch (const std::exception& e) {
      if (mpi.size() <= 1) throw;  // main prints it and sets the exit code
      std::fprintf(stderr, "cvsid: error: rank %d: %s\n", mpi.rank(), e.what());
      mpi.abort(dynamic_cast<const InputError*>(&e) ? 2 : 3);
    }
  });
}

}  // namespace cvsid::cli
