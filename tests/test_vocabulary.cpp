// The enums of core/vocabulary.hpp and core/status.hpp: every name parses back to its value,
// a wrong name is an InputError naming the field, the value and the allowed names, and the codes
// written to results files are docs/schema.md's "Status codes".
#include <gtest/gtest.h>

#include <stdexcept>
#include <string>

#include "base/error.hpp"
#include "core/simulation_config.hpp"
#include "core/status.hpp"
#include "core/vocabulary.hpp"

namespace {

using namespace cvsid;

template <class E>
void expect_round_trip() {
  for (const auto& [v, n] : Names<E>::all) {
    EXPECT_EQ(to_string(v), n);
    ASSERT_TRUE(from_string<E>(n).has_value()) << n;
    EXPECT_EQ(*from_string<E>(n), v) << n;
  }
}

TEST(Vocabulary, EveryNameParsesBackToItsValue) {
  expect_round_trip<ModelKind>();
  expect_round_trip<Integrator>();
  expect_round_trip<models::ValveMode>();
  expect_round_trip<FitStatus>();
}

TEST(Vocabulary, TheCliAndFileSpellings) {  // docs/model.md model names; the --integrator values
  EXPECT_EQ(to_string(ModelKind::OpenLoop), "open-loop");
  EXPECT_EQ(to_string(ModelKind::ClosedLoop), "closed-loop");
  EXPECT_EQ(to_string(Integrator::batch), "batch");
  EXPECT_EQ(to_string(models::ValveMode::Pressure), "pressure");
  EXPECT_EQ(names_list<Integrator>(), "cvodes, batch, lanes, envelope");
}

TEST(Vocabulary, WrongNameNamesFieldValueAndTheAllowedOnes) {
  try {
    parse_integrator("rk4", "--integrator", {Integrator::cvodes, Integrator::batch});
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), "--integrator: \"rk4\" must be one of cvodes, batch");
  }
  // A value of the enum outside the allowed subset is refused like an unknown name.
  EXPECT_FALSE(from_string<Integrator>("lanes", {Integrator::cvodes, Integrator::batch}).has_value());
  EXPECT_THROW(parse_model_kind("baroreflex", "model", {ModelKind::OpenLoop, ModelKind::ClosedLoop}), InputError);
  EXPECT_EQ(parse_valve_mode("timed", "valves"), models::ValveMode::Timed);
  EXPECT_FALSE(from_string<ModelKind>("Open-Loop").has_value());  // names are exact
}

TEST(Vocabulary, StoredCodesAreTheSchemaTables) {  // docs/schema.md "Status codes"
  EXPECT_EQ(static_cast<int>(FitStatus::Converged), 0);
  EXPECT_EQ(static_cast<int>(FitStatus::NotConverged), 1);
  EXPECT_EQ(static_cast<int>(FitStatus::Failed), 2);
  EXPECT_EQ(static_cast<long>(RowStatus::NotRun), -1);
  EXPECT_EQ(static_cast<long>(RowStatus::Invalid), 5);
  EXPECT_EQ(row_status(SimStatus::Ok), RowStatus::Ok);
  EXPECT_EQ(row_status(SimStatus::NonFinite), RowStatus::NonFinite);
  EXPECT_EQ(row_status(SimStatus::StepCollapse), RowStatus::StepCollapse);
  EXPECT_EQ(row_status(SimStatus::TooManySteps), RowStatus::TooManySteps);
  EXPECT_EQ(row_status(SimStatus::SolverError), RowStatus::SolverError);
  EXPECT_EQ(static_cast<long>(row_status(SimStatus::Implausible)), 6);
  EXPECT_FALSE(computed(RowStatus::NotRun));
  EXPECT_TRUE(computed(RowStatus::Invalid));
}

// core/simulation_config.hpp: the fit kernel (lanes) applies to model D only, with one message
// for every caller (docs/model.md: only model D has the held-mode form group_solo.hpp integrates);
// the default integrator is lanes for D, batch for many instances of another model, else cvodes.
TEST(SimulationSettings, LanesAppliesToClosedLoopOnlyWithOneMessage) {
  for (const auto& [m, name] : Names<ModelKind>::all) {
    const bool d = m == ModelKind::ClosedLoop;
    EXPECT_EQ(lanes_violation(Integrator::lanes, name).empty(), d) << name;
    EXPECT_TRUE(lanes_violation(Integrator::cvodes, name).empty()) << name;
    EXPECT_TRUE(lanes_violation(Integrator::batch, name).empty()) << name;
  }
  std::string msg;
  try {
    check_lanes_applies(Integrator::lanes, ModelKind::OpenLoop, "--integrator");
  } catch (const InputError& e) {
    msg = e.what();
  }
  EXPECT_EQ(msg, "--integrator lanes: applies to model closed-loop only (the fit kernel integrates its held-mode form; "
                 "model open-loop has none)");
  EXPECT_EQ(simulation_integrator(std::nullopt, ModelKind::ClosedLoop, false, "integrator"), Integrator::lanes);
  EXPECT_EQ(simulation_integrator(std::nullopt, ModelKind::OpenLoop, true, "integrator"), Integrator::batch);
  EXPECT_EQ(simulation_integrator(std::nullopt, ModelKind::Controller, false, "integrator"), Integrator::cvodes);
  EXPECT_EQ(simulation_integrator(Integrator::batch, ModelKind::ClosedLoop, false, "integrator"), Integrator::batch);
  EXPECT_THROW(simulation_integrator(Integrator::lanes, ModelKind::Controller, false, "integrator"), InputError);
}

}  // namespace
