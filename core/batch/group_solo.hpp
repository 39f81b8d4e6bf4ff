// One instance on the fit kernel (core/batch/group_rodas.hpp) behind the interface of Cvodes<M>
// (constructor (model, params, inputs, options), initial_state(), run(t0, x0, t_end,
// observers)), so that drivers written for one integrator (core/simulate.hpp) run it too:
// simulate<M, batch::GroupSolo<M>>(...). Models with held modes only (model D). The instance
// occupies lane 0 and the other lanes copy it, so a plain simulation steps exactly as the
// nominal lane of a fit does. Thread-safety: one GroupSolo per thread.
#pragma once
#include <memory>
#include <span>
#include <vector>

#include "core/batch/group_rodas.hpp"

namespace cvsid::batch {

template <HeldModeModel M>
class GroupSolo {
 public:
  GroupSolo(const M& model, std::span<const double> params, const InputSignals* inputs, const BatchOptions& opt)
      : model_(model), p_(params.begin(), params.end()), inputs_(inputs), opt_(opt) {
    opt_.validate();
  }
  std::vector<double> initial_state() const {
    std::vector<double> x(M::NX);
    model_.template initial_state<double>(p_.data(), x.data());
    return x;
  }
  // Integrates from (t0, x0) to t_end; numerical failures are statuses (never thrown).
  SimOutcome run(double t0, std::span<const double> x0, double t_end, std::span<Observer* const> observers) {
    const std::vector<std::vector<double>> lanes{p_}, starts{std::vector<double>(x0.begin(), x0.end())};
    const std::vector<std::vector<Observer*>> obs{std::vector<Observer*>(observers.begin(), observers.end())};
    auto kernel = std::make_unique<GroupRodas<M>>(model_, opt_);  // large: keep it off the stack
    return kernel->run(lanes, inputs_, t0, t_end, obs, starts);
  }

 private:
  M model_;
  std::vector<double> p_;
  const InputSignals* inputs_;
  BatchOptions opt_;
};

}  // namespace cvsid::batch
