#include "core/models/closed_loop.hpp"
#include "core/model_traits.hpp"

#include "core/models/baroreflex.hpp"
#include "core/models/parameter_sets.hpp"

namespace cvsid::models {

static_assert(Model<ClosedLoop>, "the model contract: core/model_traits.hpp");

// Defaults: docs/model.md "Model D": model A's circulation rows, the ventricles, model B's
// baroreflex rows (Table 4.1) with model D's rule for K1, D0 and L1 (docs/model.md: positive in
// model D, where Emax = L1 D0 - sigma must stay a contractility and B_b a reflex; model B allows
// zero), then the exercise extensions.
static std::vector<ParamInfo> make_params() {
  static_assert(ClosedLoop::ESV - ClosedLoop::P_mid == Baroreflex::ESV - Baroreflex::P_mid, "model B's rows in model B's order");
  std::vector<ParamInfo> v(OpenLoop::params().begin(), OpenLoop::params().begin() + OpenLoop::R_closed + 1);
  const ParamInfo ventricles[] = {
      {"Emin_lv", "mmHg/ml", 0.06, Rule::Positive, "LV end-diastolic (minimum) elastance"},
      {"Emin_rv", "mmHg/ml", 0.04, Rule::Positive, "RV minimum elastance"},
      {"Emax_rv", "mmHg/ml", 0.55, Rule::Positive, "RV maximum elastance"},
      {"tau_map", "s", 1.5, Rule::Positive, "time constant of the sensed arterial pressure Pbar"},
  };
  v.insert(v.end(), std::begin(ventricles), std::end(ventricles));
  v.insert(v.end(), Baroreflex::params().begin(), Baroreflex::params().end());
  for (int i : {ClosedLoop::K1, ClosedLoop::D0, ClosedLoop::L1}) v[static_cast<size_t>(i)].rule = Rule::Positive;
  const ParamInfo exercise[] = {
      {"k_w", "-", 3.25, Rule::NonNegative, "metabolic vasodilation of R_Sar with workload"},
      {"g_w", "-", 0.5, Rule::Fraction, "central-command reduction of G_h with workload"},
      {"k_v", "-", 1.0, Rule::NonNegative, "venous elastance increase with workload"},
      {"G_R", "ml/mmHg", 4.0, Rule::Any, "vasomotor gain on R_Sar (per mmHg/ml of sigma)"},
      {"sigma_0", "mmHg/ml", 0.12, Rule::Any, "sigma at which R_Sar equals its base value"},
      {"k_e", "-", 5.5, Rule::NonNegative, "exercise inotropy: fractional rise of Emax and Emax_rv at workload 1"},
      {"k_mp", "-", 0.5, Rule::NonNegative, "muscle pump: venous elastance rise it saturates at"},
      {"w_mp", "-", 0.25, Rule::Positive, "muscle pump: workload scale of its saturation"},
  };
  // k_w, k_e, k_mp: docs/model.md note (9), chosen so that the Bruce test meets the literature
  // ranges of its reference table; legacy-exercise below holds the former values.
  v.insert(v.end(), std::begin(exercise), std::end(exercise));
  return v;
}

std::span<const ParamInfo> ClosedLoop::params() {
  static const std::vector<ParamInfo> t = make_params();
  return t;
}

// docs/model.md "Parameter sets": legacy-exercise is the exercise response the defaults had
// before note (9) (the synthetic cohort's truth, the conformance data): the exercise terms at
// their former values, the terms of note (9) off, so the equations are exactly the former ones.
std::span<const ParamSet> ClosedLoop::parameter_sets() {
  static constexpr ParamValue legacy[] = {
      {"k_w", 0.3}, {"g_w", 0.5}, {"k_v", 1.0}, {"G_R", 4.0}, {"sigma_0", 0.12}, {"k_e", 0.0}, {"k_mp", 0.0},
  };
  static const ParamSet sets[] = {
      {"legacy-exercise", "model D's exercise terms before the physiological defaults (docs/model.md)", legacy},
  };
  return sets;
}

std::span<const char* const> ClosedLoop::state_names() {
  static const char* const names[NX] = {"V_ao", "V_sa", "V_sv", "V_ra", "V_pa", "V_par", "V_pv", "V_la", "Q_ao", "Q_sa",
                                        "Q_sv", "Q_pa", "Q_par", "Q_pv", "V_lv", "V_rv", "Pbar", "x1", "S", "phi"};
  return names;
}

std::span<const char* const> ClosedLoop::observable_names() {
  static const char* const names[] = {
      "p_ao", "p_sa", "p_sv", "p_ra", "p_pa", "p_par", "p_pv", "p_la", "p_lv", "p_rv",
      "q_ao", "q_sa", "q_sv", "q_pa", "q_par", "q_pv", "q_av", "q_mv", "q_tv", "q_pvalve",
      "v_ao", "v_sa", "v_sv", "v_ra", "v_pa", "v_par", "v_pv", "v_la", "v_lv", "v_rv",
      "emax", "esp", "map", "b_prime", "b_b", "s", "sigma", "hr", "workload", "r_sar"};
  return names;
}

}  // namespace cvsid::models
