// `cvsid simulate --batch params.csv`: reads the instances (data/instances.hpp, core/params.hpp
// instance_params), runs them with the chosen integrator on --threads threads and writes /batch
// (results/batch_io.hpp batch_table). Wiring only: the numerics are core/batch (run_batch,
// run_cvodes) and core/readings.hpp (BeatReadings).
#include "cli/cmd_simulate_batch.hpp"
#include "cli/signals.hpp"

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <sstream>

#include "core/batch/run_batch.hpp"
#include "core/simulation_config.hpp"
#include "base/error.hpp"
#include "base/limits.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/parameter_sets.hpp"
#include "core/models/open_loop.hpp"
#include "core/params.hpp"
#include "core/readings.hpp"
#include "data/cohort.hpp"
#include "data/instances.hpp"
#include "data/protocols.hpp"
#include "results/batch_io.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"

namespace cvsid::cli {

namespace {

// Progress on stderr: counts instances whose integration reached t_end or (with --until-steady)
// their steady state (every 10 %). One object per instance (observer contract), listed after the
// instance's SteadyState; they share only the atomic counter, so any thread may call.
template <class M>
class Progress final : public Observer {
 public:
  Progress(std::atomic<long>& done, long total, double t_end, const SteadyState<M>* steady = nullptr)
      : done_(done), total_(total), t_end_(t_end), steady_(steady) {}
  bool on_step(double, double t_hi, double, const DenseView&) override {
    if (!counted_ && (t_hi >= t_end_ || (steady_ != nullptr && steady_->steady))) {
      counted_ = true;
      const long d = ++done_;
      if (d * 10 / total_ != (d - 1) * 10 / total_)
        std::fprintf(stderr, "  %ld/%ld instances done\n", d, total_);
    }
    return true;
  }

 private:
  std::atomic<long>& done_;
  long total_;
  double t_end_;
  const SteadyState<M>* steady_;
  bool counted_ = false;
};

// The resolved configuration of the run (core/simulation_config.hpp, as cvsid.simulate_batch records it).
std::string resolved(const SimulateBatchArgs& a, double t_end, double reading_every, size_t n,
                     std::span<const ParamInfo> table, const std::vector<double>& base) {
  return batch_config({a.model, a.valves, a.csv, n, a.steady_tol, a.max_beats, a.integrator, a.tol, t_end, reading_every,
                       a.inputs, a.protocol},
                      base, table);
}

template <class M>
std::vector<double> base_params(const SimulateBatchArgs& a) {
  auto base = models::set_defaults(M::params(), M::name, a.parameter_set);
  apply_assignments(M::params(), a.sets, base, std::string(M::name));
  return base;
}

// With a.steady_tol > 0 (--until-steady, fixed-period models) every instance runs until its own
// periodic steady state (SteadyState, as `simulate --until-steady`), at most a.max_beats of its own
// beat period, and its one reading is the steady beat (reading_time_s = NaN: the time differs per
// instance, see steady_time_s); otherwise all run to t_end and are read every reading_every s.
template <class M>
void run(const SimulateBatchArgs& a, const M& model, const InputSignals* sig, const Common& common,
         const std::vector<double>& base, double t_end, double reading_every) {
  const bool steady = a.steady_tol > 0;
  if (!steady && !(t_end > 0)) throw InputError("--duration=" + std::to_string(t_end) + ": must be > 0 s");
  if (!steady && !(reading_every > 0 && reading_every <= t_end))
    throw InputError("--sample-every=" + std::to_string(reading_every) + ": must be within (0, " +
                     std::to_string(t_end) + "] s (one beat-wise reading every S seconds)");
  const InstanceTable in = data::read_instance_table(a.csv);
  const std::vector<std::vector<double>> params = instance_params(in, M::params(), base, M::name);
  {  // /batch holds 6 series (SBP/DBP/MAP at ao, sa) x readings per instance: estimated before any work
    const double R_est = steady ? 1.0 : std::floor(t_end / reading_every);
    limits::check_bytes(8.0 * 6.0 * R_est * static_cast<double>(in.ids.size()), a.max_output_gb * 1e9, "--out " + a.out,
                        std::to_string(in.ids.size()) + " instances x " + std::to_string(static_cast<long long>(R_est)) +
                            " readings x 6 series",
                        "--max-output", "raise --sample-every or lower --duration/--beats");
  }
  const size_t N = in.ids.size();
  std::vector<double> times;
  if (!steady)
    for (long k = 1; k * reading_every <= t_end * (1 + 1e-12); ++k) times.push_back(k * reading_every);
  std::vector<double> t_end_of(N, t_end), period(N, 0.0);
  if (steady)
    for (size_t i = 0; i < N; ++i) {
      period[i] = M::beat_period(0.0, params[i].data(), nullptr);
      t_end_of[i] = a.max_beats * period[i];
    }

  batch::check_tolerances(a.integrator, a.tol);
  // Lock and check the output first: a refused --out fails before any work is done.
  results::Output output({a.out, std::string(results::schema::kBatch), {a.csv, a.inputs}, a.force});
  const SignalGuard on_signal(discard_on_signal("cvsid simulate", output.temp(), output.target()));
  auto file = output.create(
      {CVSID_VERSION, common.command_line, resolved(a, t_end, reading_every, N, M::params(), base), {}});

  const std::vector<std::string> sites{"ao", "sa"};
  std::vector<std::unique_ptr<BeatReadings<M>>> readings(N);
  std::vector<std::unique_ptr<SteadyState<M>>> steadies(N);
  std::atomic<long> done{0};
  std::vector<std::unique_ptr<Progress<M>>> progress(N);
  std::vector<std::vector<Observer*>> obs(N);
  std::vector<batch::BatchJob> jobs(N);
  for (size_t i = 0; i < N; ++i) {
    std::vector<double> ti = times;
    if (steady)  // a reading at the end of every beat: the one where the instance became steady is kept
      for (int k = 1; k <= a.max_beats; ++k) ti.push_back(k * period[i]);
    readings[i] = std::make_unique<BeatReadings<M>>(model, params[i], sig, std::move(ti), sites, 0.0);
    obs[i] = {readings[i].get()};
    if (steady) {
      steadies[i] = std::make_unique<SteadyState<M>>(model, params[i], 0.0, a.steady_tol);
      obs[i].push_back(steadies[i].get());
    }
    progress[i] = std::make_unique<Progress<M>>(done, static_cast<long>(N), t_end_of[i], steadies[i].get());
    obs[i].push_back(progress[i].get());
    jobs[i] = batch::BatchJob{params[i], sig, 0.0, t_end_of[i], {}, obs[i]};
  }
  if (steady)
    std::fprintf(stderr, "cvsid simulate --batch: %zu instances of %s, each until steady (tol %g, at most %d beats), integrator %s, %d thread(s)...\n",
                 N, std::string(M::name).c_str(), a.steady_tol, a.max_beats, std::string(to_string(a.integrator)).c_str(), common.threads);
  else
    std::fprintf(stderr, "cvsid simulate --batch: %zu instances of %s, %.6g s each, integrator %s, %d thread(s)...\n", N,
                 std::string(M::name).c_str(), t_end, std::string(to_string(a.integrator)).c_str(), common.threads);
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<SimOutcome> out = batch::run_jobs(model, std::span<const batch::BatchJob>(jobs), a.integrator, a.tol, common.threads);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  // --until-steady: the one reading of an instance is the beat that ended steady (none if it never was).
  std::vector<std::vector<ReadingSeries>> steady_beat(steady ? N : 0);
  for (size_t i = 0; i < steady_beat.size(); ++i)
    for (const ReadingSeries& rs : readings[i]->series()) {
      ReadingSeries& b = steady_beat[i].emplace_back();
      if (!steadies[i]->steady) continue;
      const size_t k = static_cast<size_t>(steadies[i]->beats() - 1);
      b.sbp = {rs.sbp[k]}, b.dbp = {rs.dbp[k]}, b.map = {rs.map[k]};
    }
  results::BatchTable tab = results::batch_table(
      std::string(M::name), a.integrator, a.tol, in.ids, M::params(), params, out,
      steady ? std::vector<double>{std::numeric_limits<double>::quiet_NaN()} : times, sites,
      [&](size_t i) -> const std::vector<ReadingSeries>& { return steady ? steady_beat[i] : readings[i]->series(); });
  size_t failed = 0, unsteady = 0;
  for (size_t i = 0; i < N; ++i) {
    failed += out[i].ok() ? 0 : 1;
    if (steady && out[i].ok() && !steadies[i]->steady) {
      ++unsteady;
      tab.message[i] = "not steady within --max-beats=" + std::to_string(a.max_beats) + " (last change " +
                       std::to_string(steadies[i]->change) + ")";
    }
  }
  if (steady)
    for (size_t i = 0; i < N; ++i) {
      const bool ok = steadies[i]->steady;
      tab.steady.push_back(ok ? 1 : 0);
      tab.beats.push_back(steadies[i]->beats());
      tab.steady_change.push_back(steadies[i]->change);
      tab.steady_time.push_back(ok ? steadies[i]->beats() * period[i] : std::numeric_limits<double>::quiet_NaN());
    }
  results::write_batch(file, tab);
  output.commit(file);
  double simulated = 0;
  for (const SimOutcome& o : out) simulated += o.t_reached;
  std::fprintf(stderr, "cvsid simulate --batch: %zu instances, %zu failed%s, %.3f s wall (%.0f simulated s/s) -> %s\n", N,
               failed, steady ? (", " + std::to_string(unsteady) + " not steady").c_str() : "", wall,
               simulated / std::max(wall, 1e-9), a.out.c_str());
  for (size_t i = 0; i < N && failed + unsteady > 0; ++i)
    if (!tab.message[i].empty()) std::fprintf(stderr, "  %s: %s\n", in.ids[i].c_str(), tab.message[i].c_str());
  if (N > 0 && failed == N)  // nothing usable came out: the run must not look like a success
    throw InputError("all " + std::to_string(N) + " instances failed (first: " + tab.message[0] + "); statuses in " + a.out);
}

}  // namespace

void simulate_batch(const SimulateBatchArgs& a, const Common& common) {
  check_lanes_applies(a.integrator, a.model, "--integrator");
  if (a.model == ModelKind::OpenLoop) {
    models::OpenLoop m;
    m.valves = a.valves;
    if (!a.inputs.empty() || !a.protocol.empty()) throw InputError("--model open-loop has no input signals (--inputs/--protocol)");
    const auto base = base_params<models::OpenLoop>(a);
    const double T = models::OpenLoop::beat_period(0.0, base.data(), nullptr);  // base period (rows may change T)
    if (a.beats < 0) throw InputError("--beats=" + std::to_string(a.beats) + ": must be >= 1");
    if (a.steady_tol > 0 && a.reading_every > 0)
      throw InputError("--sample-every: not used with --until-steady (the one reading is the steady beat)");
    if (a.steady_tol > 0 && (a.beats > 0 || a.duration > 0))
      throw InputError("--until-steady: excludes --beats and --duration (each instance runs to its own steady state)");
    const double t_end = a.duration > 0 ? a.duration : (a.beats > 0 ? a.beats : 40) * T;
    run(a, m, nullptr, common, base, t_end, a.reading_every > 0 ? a.reading_every : T);
  } else if (a.model == ModelKind::ClosedLoop) {
    if (a.beats != 0) throw InputError("--beats: --model closed-loop runs the protocol's duration (use --duration)");
    if (a.inputs.empty() == a.protocol.empty())
      throw InputError("--model closed-loop needs exactly one of --inputs FILE.csv or --protocol rest|walk|run|bruce");
    const data::InputSeries s = a.inputs.empty() ? data::protocol_by_name(a.protocol) : data::read_inputs(a.inputs);
    InputSignals sig;
    sig.channels = {PiecewiseLinear{s.time_s, s.hr_bpm}, PiecewiseLinear{s.time_s, s.workload}};
    run(a, models::ClosedLoop{}, &sig, common, base_params<models::ClosedLoop>(a),
        a.duration > 0 ? a.duration : s.time_s.back(),
        a.reading_every > 0 ? a.reading_every : 5.0);
  } else {
    throw InputError("--batch: --model " + std::string(to_string(a.model)) + " is not supported (known: open-loop, closed-loop)");
  }
}

}  // namespace cvsid::cli
