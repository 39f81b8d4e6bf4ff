#include "core/models/open_loop.hpp"
#include "core/model_traits.hpp"

#include <algorithm>

namespace cvsid::models {

static_assert(Model<OpenLoop>, "the model contract: core/model_traits.hpp");

namespace {
// docs/model.md Model A table (systemic rows are docs/model.md's reconstruction) and source/valve rows.
constexpr ParamInfo kParams[OpenLoop::NP] = {
    {"K_Sao", "N/m^5", 4.44e8, Rule::Positive, "aortic elastance"},
    {"R_Sao", "Ns/m^5", 60e5, Rule::Positive, "aortic resistance"},
    {"I_Sao", "Ns^2/m^5", 1e5, Rule::Positive, "aortic inertance"},
    {"K_Sar", "N/m^5", 6.0e7, Rule::Positive, "systemic arterial elastance"},
    {"R_Sar", "Ns/m^5", 1267e5, Rule::Positive, "systemic arterial resistance"},
    {"I_Sar", "Ns^2/m^5", 2.4e5, Rule::Positive, "systemic arterial inertance"},
    {"K_Svn", "N/m^5", 1.33e6, Rule::Positive, "systemic venous elastance"},
    {"R_Svn", "Ns/m^5", 100e5, Rule::Positive, "systemic venous resistance"},
    {"I_Svn", "Ns^2/m^5", 1.7e5, Rule::Positive, "systemic venous inertance"},
    {"K_Sra", "N/m^5", 2e7, Rule::Positive, "right atrial elastance"},
    {"K_PAR", "N/m^5", 14.92e8, Rule::Positive, "pulmonary artery elastance"},
    {"R_PAR", "Ns/m^5", 45e5, Rule::Positive, "pulmonary artery resistance"},
    {"I_PAR", "Ns^2/m^5", 1e5, Rule::Positive, "pulmonary artery inertance"},
    {"K_Par", "N/m^5", 5e7, Rule::Positive, "pulmonary arteries elastance"},
    {"R_Par", "Ns/m^5", 110e5, Rule::Positive, "pulmonary arteries resistance"},
    {"I_Par", "Ns^2/m^5", 2.4e5, Rule::Positive, "pulmonary arteries inertance"},
    {"K_Pvn", "N/m^5", 3.33e6, Rule::Positive, "pulmonary venous elastance"},
    {"R_Pvn", "Ns/m^5", 25e5, Rule::Positive, "pulmonary venous resistance"},
    {"I_Pvn", "Ns^2/m^5", 1.7e5, Rule::Positive, "pulmonary venous inertance"},
    {"K_Pla", "N/m^5", 2e7, Rule::Positive, "left atrial elastance"},
    {"R_open", "Ns/m^5", 1e5, Rule::Positive, "valve resistance when open"},
    {"R_closed", "Ns/m^5", 1e13, Rule::Positive, "valve resistance when closed"},
    {"Ps_lv", "mmHg", 120, Rule::Positive, "LV source systolic pressure"},
    {"Pd_lv", "mmHg", 5, Rule::NonNegative, "LV source diastolic pressure"},
    {"Ps_rv", "mmHg", 21, Rule::Positive, "RV source systolic pressure"},
    {"Pd_rv", "mmHg", 2, Rule::NonNegative, "RV source diastolic pressure"},
    {"T", "s", 0.75, Rule::Positive, "beat period (80 bpm)"},
    {"Tsys", "s", 0.34, Rule::Positive, "systolic duration of the sources"},
};
constexpr const char* kStates[OpenLoop::NX] = {"V_ao", "V_sa", "V_sv", "V_ra", "V_pa", "V_par", "V_pv",
                                               "V_la", "Q_ao", "Q_sa", "Q_sv", "Q_pa", "Q_par", "Q_pv"};
constexpr const char* kObs[] = {
    "p_ao", "p_sa", "p_sv", "p_ra", "p_pa", "p_par", "p_pv", "p_la", "p_lv", "p_rv",
    "q_ao", "q_sa", "q_sv", "q_pa", "q_par", "q_pv", "q_av", "q_mv", "q_tv", "q_pvalve",
    "v_ao", "v_sa", "v_sv", "v_ra", "v_pa", "v_par", "v_pv", "v_la"};
}  // namespace

std::span<const ParamInfo> OpenLoop::params() { return kParams; }
std::span<const char* const> OpenLoop::state_names() { return kStates; }
std::span<const char* const> OpenLoop::observable_names() { return kObs; }

double OpenLoop::next_breakpoint(double t, const double* p) const {
  const double Tb = p[T];
  const double k = std::floor(t / Tb);
  // Breakpoints within a beat (tau). Timed valves add their switching instants.
  double cand[10];
  int n = 0;
  cand[n++] = 0.0;
  cand[n++] = std::min(p[Tsys], Tb);
  if (valves == ValveMode::Timed)
    for (double b : {wrap_close, pv_open, av_open, av_close, pv_close, tv_open, mv_open})
      if (b < Tb) cand[n++] = b;
  const double eps = 1e-12 * (1.0 + std::abs(t));
  double best = (k + 2) * Tb;
  for (double kk : {k, k + 1})
    for (int i = 0; i < n; ++i) {
      double tb = kk * Tb + cand[i];
      if (tb > t + eps && tb < best) best = tb;
    }
  return best;
}

}  // namespace cvsid::models
