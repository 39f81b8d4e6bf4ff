// studies/study_runner.hpp: the study's rows in batches, committed to OUT.part (or OUT.rank<k>),
// resume, the merge of the rank files and the analysis.
#include "studies/study_runner.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <optional>
#include <stdexcept>

#include "base/error.hpp"
#include "base/format.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"
#include "results/study_io.hpp"
#include "studies/study.hpp"
#include "studies/study_table.hpp"

namespace cvsid::studies {

namespace {

// The file at `path` opened to continue it, or nullopt with `why` when it holds nothing to
// continue: a run stopped (killed, or on a full disk) while creating it left no /study table.
std::optional<results::File> open_to_continue(const std::string& path, std::string& why) {
  try {
    results::File f = results::File::open(path, results::Mode::ReadWrite);
    if (f.exists(std::string(results::schema::kStudy) + "/status")) return f;
    why = "it holds no /study table yet: the run stopped while creating it";
  } catch (const InputError& e) {
    why = e.what();
  }
  return std::nullopt;
}

// Opens `path` to continue it (checking it holds this study), or creates it.
results::File open_or_create(const std::string& path, bool resume, const StudyConfig& c, const results::StudyLayout& l,
                             const results::RootInfo& info, int ranks, results::StudyProgress& p,
                             const std::function<void(const std::string&)>& report) {
  std::string why;
  std::optional<results::File> part = resume && std::filesystem::exists(path) ? open_to_continue(path, why) : std::nullopt;
  if (!why.empty()) report("--resume: " + path + " cannot be continued (" + why + "): starting the study anew");
  if (part) {
    results::File f = std::move(*part);
    if (f.read_root_info().config != c.resolved)
      throw InputError(path + ": --resume: the file was written by a different configuration than " + c.source +
                       " (compare its `config` attribute; rerun without --resume to start over)");
    const std::int64_t had = f.has_attr("/study", "mpi_size") ? f.read_attr_int("/study", "mpi_size") : 1;
    if (had != ranks)
      throw InputError(path + ": --resume: written by " + std::to_string(had) + " MPI rank(s), now " +
                       std::to_string(ranks) + " (resume with the same rank count)");
    p = results::read_study_progress(f, l);
    return f;
  }
  results::File f = results::File::create(path, info);
  results::create_study(f, l);
  if (ranks > 1) f.write_attr_int("/study", "mpi_size", ranks);
  f.flush();
  p.outputs.assign(l.M() * l.output_names.size(), NAN);
  p.status.assign(l.M(), RowStatus::NotRun);
  return f;
}

std::string rank_path(const std::string& out, int k) { return out + ".rank" + std::to_string(k); }

}  // namespace

StudySummary run_study(const StudyRun& a, const Ranks& ranks) {
  const StudyConfig cfg = read_study_config(a.config);
  {  // the study's tables before they exist: design unit + values + stored samples (3 x P), outputs (Q), status
    const double M = design_rows(cfg.design, cfg.factors);
    const double P = static_cast<double>(cfg.factors.size()), Q = static_cast<double>(output_names(cfg).size());
    limits::check_bytes(8.0 * M * (3 * P + Q + 1), a.max_output_gb * 1e9, a.config + ": design",
                        std::to_string(static_cast<long long>(M)) + " samples x (3 x " + std::to_string(cfg.factors.size()) +
                            " factors + " + std::to_string(static_cast<long long>(Q)) + " outputs + status) doubles",
                        "--max-output", "lower the design's N, r or levels");
  }
  const Design design = make_design(cfg.design, cfg.factors, a.config + ": design");
  const results::StudyLayout layout = layout_of(cfg, design);
  const results::RootInfo info{a.engine_version, a.command_line, cfg.resolved, {}};
  const std::size_t M = design.M, Q = layout.output_names.size();
  const int rank = ranks.rank(), size = ranks.size();
  const bool lead = rank == 0;
  // Ranks own whole units of samples in turn (sample_unit: the lanes kernel's packs), so a
  // sample's pack-mates do not depend on the rank count.
  const std::size_t unit = sample_unit(cfg);
  auto owner = [&](std::size_t i) { return static_cast<int>((i / unit) % static_cast<std::size_t>(size)); };
  auto report = [&](const std::string& line) {
    if (lead && a.progress) a.progress(line);
  };
  StudySummary sum;
  sum.samples = M;
  // One process writes OUT.part (renamed onto OUT when the study is complete); with ranks each
  // writes OUT.rank<k> and rank 0 merges them into OUT. The lead takes the lock and checks OUT
  // before any rank touches a file (a refusal aborts every rank at the barrier).
  std::optional<results::Output> output;
  std::vector<std::string> inputs{a.config};  // the config and every file it names
  inputs.insert(inputs.end(), cfg.files.begin(), cfg.files.end());
  if (lead)
    output.emplace(results::OutputSpec{a.out, std::string(results::schema::kStudy), inputs, a.force,
                                       size > 1 ? results::OutputSpec::Kind::Whole : results::OutputSpec::Kind::Incremental});
  ranks.barrier();
  const std::string path = size > 1 ? rank_path(a.out, rank) : output->temp();
  const bool copied = size == 1 && a.resume && !output->has_part() && std::filesystem::exists(output->target());
  if (copied) std::filesystem::copy_file(output->target(), path);  // a finished study: only the indices are recomputed

  // An unwritable OUT fails here, before any simulation.
  results::StudyProgress prog;
  const bool fresh = !a.resume || !std::filesystem::exists(path);
  if (a.resume && fresh && (size == 1 || !std::filesystem::exists(a.out)))
    report("--resume: no " + path + " yet, starting the study");
  results::File f = [&] {
    try {
      return open_or_create(path, a.resume, cfg, layout, info, size, prog, report);
    } catch (...) {
      if (copied) std::filesystem::remove(path);  // the copy of a refused OUT is not a run to resume
      throw;
    }
  }();
  if (size > 1 && fresh && a.resume && std::filesystem::exists(a.out)) {
    // A rank file is gone (deleted after an earlier merge): take this rank's rows from OUT.
    const results::File g = results::File::open(a.out, results::Mode::ReadOnly);
    if (g.read_root_info().config != cfg.resolved)
      throw InputError(a.out + ": --resume: the file was written by a different configuration than " + cfg.source);
    const results::StudyProgress old = results::read_study_progress(g, layout);
    std::vector<std::size_t> rows;
    std::vector<double> o;
    std::vector<RowStatus> s;
    for (std::size_t i = 0; i < M; ++i)
      if (owner(i) == rank && computed(old.status[i])) {
        rows.push_back(i);
        s.push_back(old.status[i]);
        o.insert(o.end(), &old.outputs[i * Q], &old.outputs[i * Q] + Q);
        std::copy_n(&old.outputs[i * Q], Q, &prog.outputs[i * Q]);
        prog.status[i] = old.status[i];
      }
    results::write_study_rows(f, rows, o, s, Q);
  }
  std::vector<std::size_t> pending;
  std::size_t mine = 0;
  for (std::size_t i = 0; i < M; ++i)
    if (owner(i) == rank) {
      ++mine;
      if (!computed(prog.status[i])) pending.push_back(i);
    }
  sum.resumed = mine - pending.size();
  report(layout.design + " design, " + std::to_string(M) + " samples x " + std::to_string(Q) + " outputs" +
         (size > 1 ? ", " + std::to_string(size) + " MPI ranks" : "") + ", " + std::to_string(a.threads) + " thread(s)" +
         (a.resume ? ", resuming: " + std::to_string(sum.resumed) + " done" : "") + (size > 1 ? " (progress of rank 0)" : ""));

  const std::size_t B = a.batch > 0 ? a.batch : default_batch_size(cfg, a.threads, pending.size());
  const auto start = std::chrono::steady_clock::now();
  auto last_print = start - std::chrono::hours(1);
  std::vector<double> out;
  std::vector<RowStatus> st;
  for (std::size_t b = 0, e = 0; b < pending.size(); b = e) {
    e = batch_end(cfg, pending, b, B);
    const std::span<const std::size_t> rows(pending.data() + b, e - b);
    out.assign(rows.size() * Q, NAN);
    st.assign(rows.size(), RowStatus::NotRun);
    evaluate_samples(cfg, design, rows, a.threads, out, st);
    results::write_study_rows(f, rows, out, st, Q);
    for (std::size_t k = 0; k < rows.size(); ++k) {
      std::copy_n(&out[k * Q], Q, &prog.outputs[rows[k] * Q]);
      prog.status[rows[k]] = st[k];
    }
    sum.computed += rows.size();
    const auto now = std::chrono::steady_clock::now();
    const std::size_t done_now = b + rows.size();
    if (now - last_print >= std::chrono::seconds(1) || done_now == pending.size()) {
      last_print = now;
      const double el = std::chrono::duration<double>(now - start).count();
      const double rate = done_now / el;
      char line[200];
      std::snprintf(line, sizeof line, "%zu/%zu samples (%.1f%%), %.3g samples/s, elapsed %s, ETA %s", sum.resumed + done_now,
                    mine, 100.0 * static_cast<double>(sum.resumed + done_now) / static_cast<double>(mine), rate,
                    clock_time(el).c_str(), clock_time(static_cast<double>(pending.size() - done_now) / rate).c_str());
      report(line);
    }
  }

  if (size > 1) {  // merge the rank files into OUT, in sample order
    f.close();
    ranks.barrier();
    if (lead) {
      results::StudyProgress all;
      all.outputs.assign(M * Q, NAN);
      all.status.assign(M, RowStatus::NotRun);
      for (int k = 0; k < size; ++k) {
        const results::StudyProgress p =
            results::read_study_progress(results::File::open(rank_path(a.out, k), results::Mode::ReadOnly), layout);
        for (std::size_t i = 0; i < M; ++i) {
          if (owner(i) != k) continue;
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
    results::write_study_analysis(f, analysis_table(analyze(cfg, design, prog.outputs)), layout.param_names.size(), Q);
    output->commit(f);
    for (RowStatus s : prog.status) sum.failed += s != RowStatus::Ok;
    report(std::to_string(M) + " samples (" + std::to_string(sum.failed) + " failed) -> " + a.out);
  }
  ranks.barrier();
  if (size > 1 && lead)
    for (int k = 0; k < size; ++k) std::filesystem::remove(rank_path(a.out, k));
  if (lead && M > 0 && sum.failed == M)
    throw InputError("all " + std::to_string(M) + " samples failed (statuses in " + a.out + "; see docs/limits.md)");
  return sum;
}

}  // namespace cvsid::studies
