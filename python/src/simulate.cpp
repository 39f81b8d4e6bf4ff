// cvsid.simulate and cvsid.simulate_batch: one instance (core/simulate.hpp) or many
// (core/batch/run_batch.hpp) of model A or D, the same runs `cvsid simulate [--batch]` makes for
// the same settings (so the same /simulation and /batch when written to a file). Keywords
// follow the executable's options (--until-steady: until_steady=TOL, ...); messages name the keyword.
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <sstream>

#include "core/batch/run_batch.hpp"
#include "core/batch/group_solo.hpp"
#include "core/batch/solo.hpp"
#include "base/error.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "core/models/open_loop.hpp"
#include "core/readings.hpp"
#include "core/simulate.hpp"
#include "core/simulation_config.hpp"
#include "data/cohort.hpp"
#include "data/protocols.hpp"
#include "python/src/bindings.hpp"
#include "results/batch_io.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"
#include "results/simulation_io.hpp"
#include "studies/tuning.hpp"

namespace cvsid::py {

namespace {

using OptD = std::optional<double>;
using OptI = std::optional<int>;

// Model D's inputs: a built-in protocol, or arrays (time_s, hr_bpm, workload) checked by the
// inputs CSV reader's rules (data/cohort.hpp), "inputs:<line>: ..." with line = row + 2.
struct InputsArg {
  std::optional<std::vector<double>> time_s, hr_bpm, workload;
  bool given() const { return time_s.has_value(); }
};

data::InputSeries input_series(const InputsArg& in, const std::string& protocol) {
  if (!in.given()) return data::protocol_by_name(protocol);
  if (in.time_s->size() != in.hr_bpm->size() || in.time_s->size() != in.workload->size())
    throw InputError("inputs: time_s, hr_bpm and workload differ in length (" + std::to_string(in.time_s->size()) + ", " +
                     std::to_string(in.hr_bpm->size()) + ", " + std::to_string(in.workload->size()) + ")");
  std::string text = "time_s,hr_bpm,workload\n";
  for (size_t k = 0; k < in.time_s->size(); ++k)
    text += shortest((*in.time_s)[k]) + "," + shortest((*in.hr_bpm)[k]) + "," + shortest((*in.workload)[k]) + "\n";
  return data::parse_inputs(text, "inputs");
}

InputSignals signals(const data::InputSeries& s) {
  InputSignals sig;
  sig.channels = {PiecewiseLinear{s.time_s, s.hr_bpm}, PiecewiseLinear{s.time_s, s.workload}};
  return sig;
}

void reject(bool given, const std::string& keyword, const std::string& model) {
  if (given) throw InputError(keyword + ": does not apply to model " + model);
}

// "" is the executable's default (core/simulation_config.hpp simulation_integrator): lanes for
// model D, else cvodes for one instance (`many`: batch).
Integrator simulate_integrator(const std::string& integrator, ModelKind model, bool many = false) {
  std::optional<Integrator> given;
  if (!integrator.empty()) given = parse_integrator(integrator, "integrator");
  return simulation_integrator(given, model, many, "integrator");
}

ModelKind model_kind(const std::string& model, std::initializer_list<ModelKind> allowed) {
  return parse_model_kind(model, "model", allowed);
}

void check_positive(const OptD& v, const std::string& keyword, const std::string& unit) {
  if (v && !(*v > 0 && std::isfinite(*v)))
    throw InputError(keyword + "=" + shortest(*v) + ": must be > 0 " + unit + " and finite");
}

pb::dict simulation_dict(const SimulationResult& r) {
  pb::dict d;
  const auto T = static_cast<pb::ssize_t>(r.time.size());
  d["time_s"] = array(r.time);
  d["state_names"] = r.state_names;
  d["states"] = array(r.states, {T, static_cast<pb::ssize_t>(r.state_names.size())});
  pb::dict obs;
  for (size_t j = 0; j < r.obs_names.size(); ++j) {
    std::vector<double> col(r.time.size());
    for (size_t t = 0; t < r.time.size(); ++t) col[t] = r.obs[t * r.obs_names.size() + j];
    obs[pb::str(r.obs_names[j])] = array(col);
  }
  d["observables"] = obs;
  d["reading_time_s"] = array(r.reading_time);
  pb::dict rd;
  for (const ReadingSeries& s : r.readings) {
    rd[pb::str("sbp_" + s.site)] = array(s.sbp);
    rd[pb::str("dbp_" + s.site)] = array(s.dbp);
    rd[pb::str("map_" + s.site)] = array(s.map);
  }
  if (!r.flows.sv.empty()) rd["sv"] = array(r.flows.sv), rd["co"] = array(r.flows.co), rd["svr"] = array(r.flows.svr);
  d["readings"] = rd;
  d["status"] = static_cast<int>(r.outcome.status);
  d["message"] = r.outcome.message;
  d["steps"] = r.outcome.steps;
  d["steady"] = r.steady;
  d["steady_change"] = r.steady_change;
  d["beats"] = r.beats;
  return d;
}

template <class M>
SimulationResult run_one(const M& model, const std::vector<double>& p, const InputSignals* sig, Integrator integrator,
                         double rtol, double atol, const SimulationSpec& spec) {
  if constexpr (batch::HeldModeModel<M>)
    if (integrator == Integrator::lanes) return simulate<M, batch::GroupSolo<M>>(model, p, sig, batch::BatchOptions{rtol, atol}, spec);
  if (integrator == Integrator::batch) return simulate<M, batch::Solo<M>>(model, p, sig, batch::BatchOptions{rtol, atol}, spec);
  CvodesOptions opt;
  opt.rtol = rtol;
  opt.atol = atol;
  opt.validate();
  return simulate(model, p, sig, opt, spec);
}

struct SimArgs {
  std::string model;
  pb::dict params;
  InputsArg inputs;
  std::optional<std::vector<double>> ref_time_s, p_ref;  // model C's reference
  std::string protocol, valves;
  OptI beats;
  OptD duration, until_steady;
  OptI max_beats, record_beats;
  OptD sample_every, reading_every;
  double rtol = 1e-6, atol = 1e-6;
  std::string integrator, out, command;  // integrator "": the default
  bool force = false;
  Integrator integ = Integrator::cvodes;  // `integrator` resolved (simulate_integrator)
};

// Model C over a reference P_ref(t), as cli/cmd_simulate_controller.cpp: the reference arrays
// pass the P_ref CSV reader's rules ("inputs:<line>: ...").
pb::dict simulate_controller_py(const SimArgs& a) {
  using models::Controller;
  reject(a.beats.has_value(), "beats", a.model), reject(a.until_steady.has_value(), "until_steady", a.model);
  reject(a.max_beats.has_value(), "max_beats", a.model), reject(a.record_beats.has_value(), "record_beats", a.model);
  reject(!a.valves.empty(), "valves", a.model), reject(!a.protocol.empty(), "protocol", a.model);
  reject(a.reading_every.has_value(), "reading_every", a.model), reject(a.inputs.given(), "inputs (time_s, hr_bpm, workload)", a.model);
  if (!a.p_ref) throw InputError("model controller needs inputs with time_s, p_ref_mmHg (the reference pressure)");
  if (a.ref_time_s->size() != a.p_ref->size())
    throw InputError("inputs: time_s and p_ref_mmHg differ in length (" + std::to_string(a.ref_time_s->size()) + ", " +
                     std::to_string(a.p_ref->size()) + ")");
  std::string text = "time_s,p_ref_mmHg\n";
  for (size_t k = 0; k < a.p_ref->size(); ++k) text += shortest((*a.ref_time_s)[k]) + "," + shortest((*a.p_ref)[k]) + "\n";
  const data::PrefSeries ref = data::parse_pref(text, "inputs");
  auto p = default_params(Controller::params());
  apply_assignments(Controller::params(), assignments(a.params), p, a.model, "params");
  const double t0 = ref.time_s.front();
  const double t_end = studies::reference_end(ref, a.duration.value_or(0.0), "duration");
  const double dt = a.sample_every.value_or(1.0);  // the model's default sampling: 1 s
  CvodesOptions opt;
  opt.rtol = a.rtol;
  opt.atol = a.atol;
  opt.validate();
  const batch::BatchOptions bopt{a.rtol, a.atol};
  if (a.integ == Integrator::batch) bopt.validate();
  std::optional<results::Output> output;
  std::optional<results::File> file;
  if (!a.out.empty()) {
    std::ostringstream cfg;  // the executable's resolved configuration; inputs: the arrays
    cfg.precision(17);
    cfg << "model = \"controller\"\ninputs = \"(in memory)\"\nt0_s = " << t0 << "\nt_end_s = " << t_end
        << "\nintegrator = \"" << to_string(a.integ) << "\"\nrtol = " << a.rtol << "\natol = " << a.atol << "\nsample_every = " << dt
        << "\n[params]\n";
    for (size_t i = 0; i < p.size(); ++i)
      cfg << Controller::params()[i].name << " = " << p[i] << "  # " << Controller::params()[i].unit << "\n";
    output.emplace(results::OutputSpec{a.out, std::string(results::schema::kSimulation), {}, a.force});
    file.emplace(output->create({CVSID_VERSION, a.command, cfg.str(), {}}));
  }
  const PiecewiseLinear sig = studies::as_signal(ref);
  SimulationResult r;
  {
    Interrupt stop;
    {
      pb::gil_scoped_release nogil;
      const double from_ref = std::numeric_limits<double>::quiet_NaN();  // start at the steady state of P_ref(t0)
      try {
        r = a.integ == Integrator::batch
                ? models::simulate_controller<batch::Solo<Controller>>(p, sig, t0, t_end, dt, bopt, from_ref, &Interrupt::flag())
                : models::simulate_controller(p, sig, t0, t_end, dt, opt, from_ref, &Interrupt::flag());
      } catch (const Cancelled&) {  // raised below
      }
    }
    stop.raise_if_requested("cvsid.simulate interrupted (nothing written)");
  }
  if (file) {
    results::write_simulation(*file, r, a.model);
    file->write_attr_double("/simulation", "alpha", p[Controller::alpha]);
    file->write_attr_string("/simulation", "inputs", "(in memory)");
    output->commit(*file);
  }
  return simulation_dict(r);
}

pb::dict simulate_py(const SimArgs& args) {
  SimArgs a = args;
  const ModelKind kind = model_kind(a.model, {ModelKind::OpenLoop, ModelKind::ClosedLoop, ModelKind::Controller});
  a.integ = simulate_integrator(a.integrator, kind);
  check_positive(a.duration, "duration", "s");
  check_positive(a.sample_every, "sample_every", "s");
  const std::vector<std::string> sets = assignments(a.params);
  SimulationSpec spec;
  std::vector<double> p;
  std::optional<data::InputSeries> in;
  const models::ValveMode valves = a.valves.empty() ? models::ValveMode::Timed : parse_valve_mode(a.valves, "valves");
  std::span<const ParamInfo> table;
  if (kind == ModelKind::OpenLoop) {
    using M = models::OpenLoop;
    table = M::params();
    reject(a.inputs.given(), "inputs", a.model), reject(!a.protocol.empty(), "protocol", a.model);
    reject(a.reading_every.has_value(), "reading_every", a.model);
    if (a.max_beats && !a.until_steady) throw InputError("max_beats: applies with until_steady only");
    if ((a.beats ? 1 : 0) + (a.duration ? 1 : 0) + (a.until_steady ? 1 : 0) > 1)
      throw InputError("beats, duration, until_steady: give at most one");
    p = default_params(table);
    apply_assignments(table, sets, p, a.model, "params");
    const double T = M::beat_period(0.0, p.data(), nullptr);
    if (a.until_steady) {
      const int max_beats = a.max_beats.value_or(2000);
      if (max_beats < 2) throw InputError("max_beats=" + std::to_string(max_beats) + ": must be >= 2");
      if (!(*a.until_steady > 0)) throw InputError("until_steady=" + shortest(*a.until_steady) + ": must be a tolerance > 0 (mmHg, ml/s)");
      spec.steady_tol = *a.until_steady;
      spec.t_end = max_beats * T;
    } else if (a.duration) {
      spec.t_end = *a.duration;
    } else {
      const int beats = a.beats.value_or(40);
      if (beats < 1) throw InputError("beats=" + std::to_string(beats) + ": must be >= 1");
      spec.t_end = beats * T;
    }
    int record = a.record_beats.value_or(3);
    if (record < 0) throw InputError("record_beats=" + std::to_string(record) + ": must be >= 0");
    if (record == 0) record = 1 << 20;
    spec.record_span = record * T;
    spec.sample_dt = a.sample_every.value_or(1e-3);
  } else if (kind == ModelKind::ClosedLoop) {
    using M = models::ClosedLoop;
    table = M::params();
    reject(a.beats.has_value(), "beats", a.model), reject(a.until_steady.has_value(), "until_steady", a.model);
    reject(a.max_beats.has_value(), "max_beats", a.model), reject(a.record_beats.has_value(), "record_beats", a.model);
    reject(!a.valves.empty(), "valves", a.model);
    if (a.inputs.given() == !a.protocol.empty())
      throw InputError("model closed-loop needs exactly one of inputs (time_s, hr_bpm, workload) or protocol rest|walk|run|bruce");
    in = input_series(a.inputs, a.protocol);
    const std::string src = a.inputs.given() ? std::string("inputs") : "protocol " + a.protocol;
    if (in->time_s.front() > 0)
      throw InputError(src + ": inputs start at " + shortest(in->time_s.front()) +
                       " s; they must start at 0 s (the simulation starts there)");
    p = default_params(table);
    apply_assignments(table, sets, p, a.model, "params");
    spec.t_end = in->time_s.back();
    if (a.duration) {
      if (*a.duration > in->time_s.back() * (1 + 1e-12))
        throw InputError("duration=" + shortest(*a.duration) + ": beyond the end of the inputs (" + src + " ends at " +
                         shortest(in->time_s.back()) + " s)");
      spec.t_end = *a.duration;
    }
    spec.record_span = 0;
    spec.sample_dt = a.sample_every.value_or(0.01);
    const double every = a.reading_every.value_or(5.0);
    if (!(every > 0)) throw InputError("reading_every=" + shortest(every) + ": must be > 0 s");
    for (double t = every; t <= spec.t_end + 1e-9; t += every) spec.reading_times.push_back(t);
  } else {
    return simulate_controller_py(a);
  }
  spec.validate();
  std::optional<results::Output> output;
  std::optional<results::File> file;
  if (!a.out.empty()) {  // lock and check the output before any work, as the executable does
    output.emplace(results::OutputSpec{a.out, std::string(results::schema::kSimulation), {}, a.force});
    file.emplace(output->create({CVSID_VERSION, a.command,
                                 simulation_config(kind, valves, a.integ, Tolerances{a.rtol, a.atol}, spec.sample_dt, p, table),
                                 {}}));
  }
  SimulationResult r;
  {
    Interrupt stop;
    spec.cancel = &Interrupt::flag();  // SIGINT ends the run within a step (core/observer.hpp CancelCheck)
    {
      pb::gil_scoped_release nogil;
      try {
        if (kind == ModelKind::OpenLoop) {
          models::OpenLoop m;
          m.valves = valves;
          r = run_one(m, p, nullptr, a.integ, a.rtol, a.atol, spec);
        } else {
          const InputSignals sig = signals(*in);
          r = run_one(models::ClosedLoop{}, p, &sig, a.integ, a.rtol, a.atol, spec);
        }
      } catch (const Cancelled&) {  // raised below, with the GIL
      }
    }
    stop.raise_if_requested("cvsid.simulate interrupted (nothing written)");
  }
  if (file) {
    results::write_simulation(*file, r, a.model);
    output->commit(*file);
  }
  return simulation_dict(r);
}

// ---- many instances (cli/cmd_simulate_batch.cpp's run, with the table given in memory: the same
// core/params.hpp instance_params and results/batch_io.hpp batch_table)

struct BatchArgs {
  std::string model;
  std::vector<std::string> ids, columns;
  std::vector<double> values;  // (N, columns) row-major
  pb::dict params;             // the base every row starts from
  InputsArg inputs;
  std::string protocol, valves, integrator, out, command;  // integrator "": the default
  Integrator integ = Integrator::batch;                     // `integrator` resolved (simulate_integrator)
  OptI beats;
  OptD duration, sample_every;
  double rtol = 1e-6, atol = 1e-6;
  int threads = 1;
  bool force = false;
};

template <class M>
pb::dict run_batch_py(const BatchArgs& a, const M& model, const InputSignals* sig, const std::vector<double>& base,
                      double t_end, double every) {
  const std::span<const ParamInfo> table = M::params();
  if (!(every > 0 && every <= t_end))
    throw InputError("sample_every=" + shortest(every) + ": must be within (0, " + shortest(t_end) +
                     "] s (one beat-wise reading every S seconds)");
  InstanceTable in;  // the table given in memory, checked as the executable checks its CSV
  in.source = "params_table", in.ids = a.ids, in.columns = a.columns, in.values = a.values;
  const std::vector<std::vector<double>> params = instance_params(in, table, base, a.model);
  const size_t N = params.size();
  std::vector<double> times;
  for (long k = 1; k * every <= t_end * (1 + 1e-12); ++k) times.push_back(k * every);
  const size_t R = times.size();
  const Integrator integrator = a.integ;
  const Tolerances tol{a.rtol, a.atol};
  batch::check_tolerances(integrator, tol);
  if (a.threads < 1) throw InputError("threads=" + std::to_string(a.threads) + ": must be >= 1");
  std::optional<results::Output> output;
  std::optional<results::File> file;
  if (!a.out.empty()) {
    const models::ValveMode valves = a.valves.empty() ? models::ValveMode::Timed : parse_valve_mode(a.valves, "valves");
    const std::string config = batch_config({*from_string<ModelKind>(M::name), valves, "(in memory)", N, 0.0, 2000, integrator,
                                             tol, t_end, every, a.inputs.given() ? "(in memory)" : "", a.protocol},
                                            base, table);
    output.emplace(results::OutputSpec{a.out, std::string(results::schema::kBatch), {}, a.force});
    file.emplace(output->create({CVSID_VERSION, a.command, config, {}}));
  }
  const std::vector<std::string> sites{"ao", "sa"};
  std::vector<std::unique_ptr<BeatReadings<M>>> readings(N);
  std::vector<StopObserver> stop_obs(N);
  std::vector<std::vector<Observer*>> obs(N);
  std::vector<batch::BatchJob> jobs(N);
  for (size_t i = 0; i < N; ++i) {
    readings[i] = std::make_unique<BeatReadings<M>>(model, params[i], sig, times, sites, 0.0);
    obs[i] = {readings[i].get(), &stop_obs[i]};
    jobs[i] = batch::BatchJob{params[i], sig, 0.0, t_end, {}, obs[i]};
  }
  std::vector<SimOutcome> out;
  Interrupt stop;
  {
    pb::gil_scoped_release nogil;
    out = batch::run_jobs(model, std::span<const batch::BatchJob>(jobs), integrator, tol, a.threads);
  }
  stop.raise_if_requested("cvsid.simulate_batch interrupted (nothing written)");
  const results::BatchTable tab =
      results::batch_table(a.model, integrator, {a.rtol, a.atol},
                           a.ids, table, params, out, times, sites,
                           [&](size_t i) -> const std::vector<ReadingSeries>& { return readings[i]->series(); });
  if (file) {
    results::write_batch(*file, tab);
    output->commit(*file);
  }
  pb::dict d;
  d["instance_id"] = tab.instance_id;
  d["param_names"] = tab.param_names;
  d["params"] = array(tab.params, {static_cast<pb::ssize_t>(N), static_cast<pb::ssize_t>(table.size())});
  d["status"] = tab.status;
  d["message"] = tab.message;
  d["steps"] = tab.steps;
  d["reading_time_s"] = array(times);
  pb::dict o;
  for (const auto& [name, v] : tab.observables)
    o[pb::str(name)] = array(v, {static_cast<pb::ssize_t>(N), static_cast<pb::ssize_t>(R)});
  d["readings"] = o;
  return d;
}

pb::dict simulate_batch_py(BatchArgs a) {
  const ModelKind kind = model_kind(a.model, {ModelKind::OpenLoop, ModelKind::ClosedLoop});
  a.integ = simulate_integrator(a.integrator, kind, true);
  check_positive(a.duration, "duration", "s");
  check_positive(a.sample_every, "sample_every", "s");
  const std::vector<std::string> sets = assignments(a.params);
  if (kind == ModelKind::OpenLoop) {
    using M = models::OpenLoop;
    reject(a.inputs.given(), "inputs", a.model), reject(!a.protocol.empty(), "protocol", a.model);
    if (a.beats && a.duration) throw InputError("beats, duration: give at most one");
    M m;
    m.valves = a.valves.empty() ? models::ValveMode::Timed : parse_valve_mode(a.valves, "valves");
    auto base = default_params(M::params());
    apply_assignments(M::params(), sets, base, a.model, "params");
    const double T = M::beat_period(0.0, base.data(), nullptr);
    const int beats = a.beats.value_or(40);
    if (beats < 1) throw InputError("beats=" + std::to_string(beats) + ": must be >= 1");
    return run_batch_py(a, m, nullptr, base, a.duration.value_or(beats * T), a.sample_every.value_or(T));
  }
  {
    using M = models::ClosedLoop;
    reject(a.beats.has_value(), "beats", a.model), reject(!a.valves.empty(), "valves", a.model);
    if (a.inputs.given() == !a.protocol.empty())
      throw InputError("model closed-loop needs exactly one of inputs (time_s, hr_bpm, workload) or protocol rest|walk|run|bruce");
    const data::InputSeries s = input_series(a.inputs, a.protocol);
    const InputSignals sig = signals(s);
    auto base = default_params(M::params());
    apply_assignments(M::params(), sets, base, a.model, "params");
    return run_batch_py(a, M{}, &sig, base, a.duration.value_or(s.time_s.back()), a.sample_every.value_or(5.0));
  }
}

}  // namespace

void add_simulate(pb::module_& m) {
  m.def(
      "simulate",
      [](const std::string& model, const pb::dict& params, std::optional<std::vector<double>> time_s,
         std::optional<std::vector<double>> hr_bpm, std::optional<std::vector<double>> workload, const std::string& protocol,
         const std::string& valves, OptI beats, OptD duration, OptD until_steady, OptI max_beats, OptI record_beats,
         OptD sample_every, OptD reading_every, double rtol, double atol, const std::string& integrator,
         const std::string& out, bool force, const std::string& command, std::optional<std::vector<double>> ref_time_s,
         std::optional<std::vector<double>> p_ref) {
        SimArgs a{model, params, {time_s, hr_bpm, workload}, ref_time_s, p_ref, protocol, valves, beats, duration,
                  until_steady, max_beats, record_beats, sample_every, reading_every, rtol, atol, integrator, out, command,
                  force};
        return simulate_py(a);
      },
      pb::arg("model"), pb::arg("params"), pb::arg("time_s"), pb::arg("hr_bpm"), pb::arg("workload"), pb::arg("protocol"),
      pb::arg("valves"), pb::arg("beats"), pb::arg("duration"), pb::arg("until_steady"), pb::arg("max_beats"),
      pb::arg("record_beats"), pb::arg("sample_every"), pb::arg("reading_every"), pb::arg("rtol"), pb::arg("atol"),
      pb::arg("integrator"), pb::arg("out"), pb::arg("force"), pb::arg("command"), pb::arg("ref_time_s"), pb::arg("p_ref"));
  m.def(
      "simulate_batch",
      [](const std::string& model, std::vector<std::string> ids, std::vector<std::string> columns, std::vector<double> values,
         const pb::dict& params, std::optional<std::vector<double>> time_s, std::optional<std::vector<double>> hr_bpm,
         std::optional<std::vector<double>> workload, const std::string& protocol, const std::string& valves, OptI beats,
         OptD duration, OptD sample_every, double rtol, double atol, const std::string& integrator, int threads,
         const std::string& out, bool force, const std::string& command) {
        BatchArgs a;
        a.model = model, a.ids = std::move(ids), a.columns = std::move(columns), a.values = std::move(values);
        a.params = params, a.inputs = {time_s, hr_bpm, workload}, a.protocol = protocol, a.valves = valves;
        a.beats = beats, a.duration = duration, a.sample_every = sample_every, a.rtol = rtol, a.atol = atol;
        a.integrator = integrator, a.threads = threads, a.out = out, a.force = force, a.command = command;
        return simulate_batch_py(a);
      },
      pb::arg("model"), pb::arg("ids"), pb::arg("columns"), pb::arg("values"), pb::arg("params"), pb::arg("time_s"),
      pb::arg("hr_bpm"), pb::arg("workload"), pb::arg("protocol"), pb::arg("valves"), pb::arg("beats"), pb::arg("duration"),
      pb::arg("sample_every"), pb::arg("rtol"), pb::arg("atol"), pb::arg("integrator"), pb::arg("threads"), pb::arg("out"),
      pb::arg("force"), pb::arg("command"));
}

}  // namespace cvsid::py
