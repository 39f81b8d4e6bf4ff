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
#include "core/batch/solo.hpp"

namespace cvsid::batch {

template <HeldModeModel M>
class GroupSolo : public SoloBase<M> {
 public:
  using SoloBase<M>::SoloBase;
  // Integrates from (t0, x0) to t_end; numerical failures are statuses (never thrown).
  SimOutcome run(double t0, std::span<const double> x0, double t_end, std::span<Observer* const> observers) {
    const std::vector<std::vector<double>> lanes{this->p_}, starts{std::vector<double>(x0.begin(), x0.end())};
    const std::vector<std::vector<Observer*>> obs{std::vector<Observer*>(observers.begin(), observers.end())};
    auto kernel = std::make_unique<GroupRodas<M>>(this->model_, this->opt_);  // large: keep it off the stack
    return kernel->run(lanes, this->inputs_, t0, t_end, obs, starts);
  }
};

}  // namespace cvsid::batch
