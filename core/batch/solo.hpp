// One instance on the batch integrator behind the interface of Cvodes<M> (constructor (model,
// params, inputs, options), initial_state(), run(t0, x0, t_end, observers)), so that drivers
// written for one integrator (core/simulate.hpp) run RODAS4 too: simulate<M, batch::Solo<M>>(...).
// The instance occupies one lane (the other lanes are ghosts), so its results are bitwise those
// of the same instance inside any batch. Thread-safety: one Solo per thread.
#pragma once
#include <memory>
#include <span>
#include <vector>

#include "core/batch/rosenbrock.hpp"

namespace cvsid::batch {

// What an adapter of one instance holds: the model, its parameters, the inputs and options;
// the integrator-specific part is run() (Solo here, GroupSolo in core/batch/group_solo.hpp).
template <class M>
class SoloBase {
 public:
  SoloBase(const M& model, std::span<const double> params, const InputSignals* inputs, const BatchOptions& opt)
      : model_(model), p_(params.begin(), params.end()), inputs_(inputs), opt_(opt) {
    opt_.validate();
  }
  std::vector<double> initial_state() const {
    std::vector<double> x(M::NX);
    model_.template initial_state<double>(p_.data(), x.data());
    return x;
  }

 protected:
  M model_;
  std::vector<double> p_;
  const InputSignals* inputs_;
  BatchOptions opt_;
};

template <class M>
class Solo : public SoloBase<M> {
 public:
  using SoloBase<M>::SoloBase;
  // Integrates from (t0, x0) to t_end; numerical failures are statuses (never thrown).
  SimOutcome run(double t0, std::span<const double> x0, double t_end, std::span<Observer* const> observers) {
    const BatchJob job{this->p_, this->inputs_, t0, t_end, x0, observers};
    std::vector<SimOutcome> out(1);
    auto integ = std::make_unique<RosenbrockBatch<M>>(this->model_, this->opt_);  // large: keep it off the stack
    integ->run(std::span<const BatchJob>(&job, 1), out);
    return out[0];
  }
};

}  // namespace cvsid::batch
