// Per-patient identification problems: what a model predicts at the patient's measurement
// times, and the parameter sensitivities of those predictions (CVODES forward sensitivities,
// exact dual-number sensitivity RHS — never difference quotients).
//
// A Problem owns one patient's data (readings and model inputs) and simulates the model for a
// full parameter vector. The weighted least-squares residuals built on it (fitting/fit.hpp) are
//     r = (model - data) / sigma   for every measured SBP and every measured DBP reading.
//
//   BeatProblem<M>      models with beat-wise readings (model D): SBP/DBP at the patient's site
//                       (ao or sa) per docs/model.md "Observables" (core/readings.hpp BeatReadings),
//                       driven by the patient's HR/workload inputs. The run starts at the first
//                       input sample from the model's initial state.
//   ControllerProblem   model C: data are (t, measured p_sa) with p_sa = the MAP of the readings
//                       (DBP + (SBP - DBP)/3, docs/model.md model B), model value p_sa(t) at the
//                       reading time (the model has no heartbeat); P_ref(t) is the input. For it
//                       the prediction's sbp holds p_sa and dbp is NaN (not used).
//
// Units: times s, pressures mmHg, parameters docs/model.md units (the models' tables).
// Thread-safety: a Problem is immutable after construction; simulate() is const and builds its
// own integrator, so one Problem may be evaluated from one thread at a time per call and
// different Problems from different threads concurrently.
#pragma once
#include <cmath>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/cvodes.hpp"
#include "core/inputs.hpp"
#include "core/params.hpp"
#include "core/status.hpp"
#include "core/vocabulary.hpp"
#include "data/cohort.hpp"

namespace cvsid::fitting {

// Measurements as the fit sees them. All vectors have the same length; NaN = not measured.
struct Readings {
  std::vector<double> time_s;  // s, strictly increasing
  std::vector<double> sbp;     // mmHg (model C: measured p_sa)
  std::vector<double> dbp;     // mmHg (model C: NaN)
};

// Model values at the reading times; dsbp/ddbp are d(value)/d(p_q) for the requested
// sensitivity parameters, reading-major [k * ns + q], in mmHg per parameter unit.
struct Prediction {
  std::vector<double> sbp, dbp, dsbp, ddbp;
};

// How model D's readings and their parameter derivatives are computed.
//   lanes   the fit kernel (core/batch/group_rodas.hpp): the nominal point and its parameter
//           perturbations in the SIMD lanes of one pack, sharing one step and event sequence;
//           derivatives are central (forward when the lanes do not suffice) differences of the
//           lanes, so a run with derivatives costs about what a run without them does.
//   envelope  the fit kernel with the beats followed along their envelope
//           (core/batch/envelope.hpp): a few exact beats, jumps over the smooth stretches;
//           readings of skipped beats interpolated. Its tolerance: envelope_tol (NaN: default).
//   cvodes  CVODES (BDF) with forward sensitivities: the reference path.
using FitIntegrator = Integrator;  // lanes | envelope | cvodes (core/vocabulary.hpp)

// Settings a fit chooses per run.
struct RunSettings {
  // CVODES path: whether the sensitivities take part in the local error test
  // (CVodeSetSensErrCon); replaces CvodesOptions::sens_error_control for this call.
  bool sens_error_control = true;
  // Multiplies the problem's rtol and atol (> 0): a fit iterates coarsely first (fit.hpp).
  double tol_scale = 1.0;
};

class Problem {
 public:
  virtual ~Problem() = default;
  // True when a run with derivatives costs no more than one without (the fit then asks for the
  // Jacobian with every evaluation).
  virtual bool derivatives_free() const { return false; }
  virtual std::span<const ParamInfo> params() const = 0;  // the model's table (names, defaults)
  virtual std::string model_name() const = 0;
  const Readings& data() const { return data_; }
  // Simulates with the full parameter vector p (the model's NP values). sens: parameter
  // indices whose derivatives are wanted (may be empty). Numerical failure is a status.
  virtual SimOutcome simulate(std::span<const double> p, const std::vector<int>& sens, Prediction& out,
                              const RunSettings& run) const = 0;
  SimOutcome simulate(std::span<const double> p, const std::vector<int>& sens, Prediction& out,
                      bool sens_error_control) const {
    return simulate(p, sens, out, RunSettings{sens_error_control, 1.0});
  }
  SimOutcome simulate(std::span<const double> p, const std::vector<int>& sens, Prediction& out) const {
    return simulate(p, sens, out, RunSettings{});
  }

 protected:
  Readings data_;
};

// Drops readings later than until_s (s); throws InputError if none is left.
Readings truncate(Readings r, double until_s, const std::string& who);

// Model D from a loaded patient (inputs HR/workload, readings at patient.site).
// opt.rtol / opt.atol are the integrator's tolerances for either integrator.
std::unique_ptr<Problem> make_closed_loop_problem(const data::PatientData& d, const std::string& site,
                                                  const CvodesOptions& opt, double until_s,
                                                  FitIntegrator integrator = FitIntegrator::cvodes,
                                                  double envelope_tol = NAN);
// Model D from explicit series (tests, benchmarks).
std::unique_ptr<Problem> make_closed_loop_problem(const InputSignals& inputs, double t0, Readings r,
                                                  const std::string& site, const CvodesOptions& opt,
                                                  FitIntegrator integrator = FitIntegrator::cvodes,
                                                  double envelope_tol = NAN);
// Model C: P_ref(t) (mmHg, piecewise linear) and the measured p_sa readings.
std::unique_ptr<Problem> make_controller_problem(const PiecewiseLinear& p_ref, Readings r, const CvodesOptions& opt);
// Model C from a manifest row: inputs is a `time_s,p_ref_mmHg` CSV, or — when the manifest has
// p_ref_column — a BP reading CSV whose chosen column is P_ref; measurements give p_sa as MAP.
std::unique_ptr<Problem> make_controller_problem(const data::Patient& patient, const CvodesOptions& opt,
                                                 double until_s);

}  // namespace cvsid::fitting
