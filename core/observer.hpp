// What an integrator shows the outside world: after every accepted step it calls each
// Observer with the step's interval and a dense-output view valid on that interval.
// Observers compute observables (sampled series, beat-wise readings, steady-state checks) and
// may ask the integrator to stop. Observers are per simulation (not thread-safe).
#pragma once
#include <atomic>
#include <stdexcept>

namespace cvsid {

class DenseView {
 public:
  virtual ~DenseView() = default;
  // State x(t) for t in [t_lo, t_hi] of the current step (SI units of the model's state).
  virtual void state(double t, double* x) const = 0;
  // Forward sensitivity dx/dp_k(t) of the k-th sensitivity parameter (only when enabled).
  virtual void sensitivity(double t, int k, double* s) const = 0;
  virtual int n_sensitivities() const = 0;
};

class Observer {
 public:
  virtual ~Observer() = default;
  // Called after each accepted step [t_lo, t_hi]; t_seg is a time strictly inside the current
  // smooth segment (for models with timed discrete states). Return false to stop integration.
  virtual bool on_step(double t_lo, double t_hi, double t_seg, const DenseView& dense) = 0;
};

// A run stopped by its cancellation flag (CancelCheck); the driver throws it instead of returning
// a partial result.
struct Cancelled : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// The cancellation hook of the drivers (core/simulate.hpp): after every accepted step it reads
// the flag (one relaxed atomic load; another thread or a signal handler sets it) and throws
// Cancelled once it is set. Every integrator ends its run on an observer's exception (Cvodes
// passes it on; the batch integrator and the lanes kernel end the run with status SolverError),
// so the one hook stops each of them within a step; the driver then calls throw_if_set().
// A null flag never cancels.
class CancelCheck final : public Observer {
 public:
  explicit CancelCheck(const std::atomic<bool>* flag) : flag_(flag) {}
  bool on_step(double, double, double, const DenseView&) override {
    throw_if_set();
    return true;
  }
  void throw_if_set() const {
    if (flag_ && flag_->load(std::memory_order_relaxed)) throw Cancelled("the run was cancelled");
  }

 private:
  const std::atomic<bool>* flag_;
};

}  // namespace cvsid
