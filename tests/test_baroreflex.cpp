// Model B (core/models/baroreflex.hpp) and `cvsid baroreflex` (cli/cmd_baroreflex.cpp).
// Sources of the numbers:
//   - docs/model.md "Model B": the Emax ranges this model gives on data/sets/thesis (to 3 decimals),
//     the thesis-reported ranges (Fig 4.9-4.11), ESV = 50 ml, the initial steady state.
//   - Closed forms of the linear stages for a MAP step (derived in the tests below).
//   - Central finite differences for the dual-number derivatives.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "core/dual.hpp"
#include "base/error.hpp"
#include "core/models/baroreflex.hpp"
#include "core/models/closed_loop.hpp"
#include "data/bp_csv.hpp"
#include "results/h5file.hpp"

namespace {

using cvsid::CvodesOptions;
using cvsid::Dual;
using cvsid::PiecewiseLinear;
using cvsid::SimulationResult;
using cvsid::models::Baroreflex;
namespace fs = std::filesystem;

CvodesOptions tight() {
  CvodesOptions o;
  o.rtol = 1e-10;
  o.atol = 1e-12;
  return o;
}

std::vector<double> defaults() { return cvsid::default_params(Baroreflex::params()); }

// Column of observable `name` in a result.
std::vector<double> column(const SimulationResult& r, const std::string& name) {
  const size_t q = r.obs_names.size();
  const size_t j = static_cast<size_t>(cvsid::observable_index<Baroreflex>(name));
  std::vector<double> c;
  for (size_t i = j; i < r.obs.size(); i += q) c.push_back(r.obs[i]);
  return c;
}

double s_curve(double map, double P_mid = 104, double k_s = 18) { return 1.0 / (1.0 + std::exp(-(map - P_mid) / k_s)); }

SimulationResult run_series(const std::string& name, double rtol = 1e-8) {
  const auto bp = cvsid::data::read_bp_readings(fs::path(CVSID_SOURCE_DIR) / "data/sets/thesis" / (name + ".csv"));
  CvodesOptions o;
  o.rtol = rtol;
  o.atol = 1e-10;
  return cvsid::models::simulate_baroreflex(defaults(), cvsid::models::map_signal(bp.time_s, bp.sbp_mmHg, bp.dbp_mmHg),
                                            o, 1.0);
}

// ---- thesis series ------------------------------------------------------------------------

struct SeriesCase {
  const char* name;
  double t_last;                       // s, last reading of the file
  double model_lo, model_hi;           // docs/model.md "On the reconstructed series ... this model gives"
  double thesis_lo, thesis_hi;         // docs/model.md "Thesis-reported ranges (Fig 4.9-4.11)"
};

void PrintTo(const SeriesCase& c, std::ostream* os) { *os << c.name; }
class ThesisSeries : public ::testing::TestWithParam<SeriesCase> {};

TEST_P(ThesisSeries, EmaxRangeMatchesModelReferenceAndThesis) {
  const SeriesCase c = GetParam();
  const SimulationResult r = run_series(c.name);
  ASSERT_TRUE(r.outcome.ok()) << r.outcome.message;
  // 1 s grid over the whole record [0, t_last], both ends included.
  ASSERT_EQ(r.time.size(), static_cast<size_t>(c.t_last) + 1);
  for (size_t i = 0; i < r.time.size(); ++i) ASSERT_DOUBLE_EQ(r.time[i], static_cast<double>(i));
  const auto e = column(r, "emax");
  const double lo = *std::min_element(e.begin(), e.end()), hi = *std::max_element(e.begin(), e.end());
  EXPECT_NEAR(lo, c.model_lo, 0.002) << c.name;
  EXPECT_NEAR(hi, c.model_hi, 0.002) << c.name;
  EXPECT_NEAR(lo, c.thesis_lo, 0.035) << c.name;
  EXPECT_NEAR(hi, c.thesis_hi, 0.035) << c.name;
  // The result does not depend on the tolerance at the printed precision.
  const auto e2 = column(run_series(c.name, 1e-11), "emax");
  for (size_t i = 0; i < e.size(); ++i) ASSERT_NEAR(e[i], e2[i], 1e-7) << c.name << " t=" << r.time[i];
}

TEST_P(ThesisSeries, EspIsFiftyMlTimesEmaxAtEverySample) {
  const SimulationResult r = run_series(GetParam().name);
  const auto e = column(r, "emax"), esp = column(r, "esp");
  ASSERT_EQ(e.size(), esp.size());
  for (size_t i = 0; i < e.size(); ++i) ASSERT_NEAR(esp[i], 50.0 * e[i], 1e-12) << "t=" << r.time[i];
}

TEST_P(ThesisSeries, InitialStateIsTheSteadyStateAtTheFirstMap) {
  const auto bp = cvsid::data::read_bp_readings(fs::path(CVSID_SOURCE_DIR) / "data/sets/thesis" /
                                                (std::string(GetParam().name) + ".csv"));
  const PiecewiseLinear map = cvsid::models::map_signal(bp.time_s, bp.sbp_mmHg, bp.dbp_mmHg);
  const double map0 = bp.dbp_mmHg[0] + (bp.sbp_mmHg[0] - bp.dbp_mmHg[0]) / 3.0;
  ASSERT_DOUBLE_EQ(map.y[0], map0);
  const Baroreflex m(map);
  const auto p = defaults();
  double x[Baroreflex::NX], dx[Baroreflex::NX];
  m.initial_state(p.data(), x);
  EXPECT_NEAR(x[Baroreflex::x1], s_curve(map0), 1e-15);             // x1 = B'_0
  EXPECT_NEAR(x[Baroreflex::S], (2.0 - 1.0) * s_curve(map0), 1e-15);  // S = G_h G_n (K1 - 1) B'_0
  const double t0 = map.t[0], u = map.at(t0);
  m.rhs(t0, t0, x, p.data(), &u, dx);
  EXPECT_EQ(dx[0], 0.0);
  EXPECT_EQ(dx[1], 0.0);
}

INSTANTIATE_TEST_SUITE_P(Model, ThesisSeries,
                         ::testing::Values(SeriesCase{"rest", 1800, 1.957, 1.994, 1.980, 1.998},
                                           SeriesCase{"walk", 1800, 1.916, 1.953, 1.926, 1.972},
                                           SeriesCase{"run", 1800, 1.808, 1.956, 1.810, 1.929},
                                           SeriesCase{"tmt", 720, 1.756, 1.887, 1.770, 1.860}),
                         [](const auto& info) { return std::string(info.param.name); });

// ---- step response of the linear stages ----------------------------------------------------

// MAP steps from map_a to map_b at t_s (a 1 ns ramp: PiecewiseLinear needs increasing times;
// it moves x1 by about (B'_1 - B'_0) 1e-9 / T1, far below the tolerance).
struct StepCase {
  const char* label;
  std::vector<std::string> sets;
  double map_a, map_b;
};

void PrintTo(const StepCase& c, std::ostream* os) { *os << c.label; }
class StepResponse : public ::testing::TestWithParam<StepCase> {};

TEST_P(StepResponse, BaroreceptorAndSympatheticStagesFollowTheirClosedForms) {
  const StepCase c = GetParam();
  auto p = defaults();
  cvsid::apply_assignments(Baroreflex::params(), c.sets, p, "baroreflex");
  const double t_s = 100, d = 1e-9, t_end = 300;
  const PiecewiseLinear map{{0, t_s, t_s + d, t_end}, {c.map_a, c.map_a, c.map_b, c.map_b}};
  const SimulationResult r = cvsid::models::simulate_baroreflex(p, map, tight(), 0.25);
  ASSERT_TRUE(r.outcome.ok()) << r.outcome.message;
  const double K1 = p[Baroreflex::K1], T1 = p[Baroreflex::T1], T2 = p[Baroreflex::T2];
  const double G = p[Baroreflex::G_h] * p[Baroreflex::G_n], K2 = p[Baroreflex::K2];
  const double LD = p[Baroreflex::L1] * p[Baroreflex::D0];
  const double B0 = s_curve(c.map_a, p[Baroreflex::P_mid], p[Baroreflex::k_s]);
  const double B1 = s_curve(c.map_b, p[Baroreflex::P_mid], p[Baroreflex::k_s]);
  const double D = B1 - B0;
  // tau = t - t_s >= 0:
  //   x1  = B1 + (B0 - B1) e^{-tau/T1}                      (T1 dx1/dt = B' - x1, x1(0) = B0)
  //   B_b = K1 B1 - x1                                      (jumps from (K1-1) B0 to K1 B1 - B0)
  //   S   = G (K1-1) B1 + A e^{-tau/T1} + C e^{-tau/T2}     (T2 dS/dt = G B_b - S, S(0) = G (K1-1) B0)
  //         A = G D T1 / (T1 - T2),  C = -G (K1-1) D - A
  const double A = G * D * T1 / (T1 - T2), C = -G * (K1 - 1) * D - A;
  const auto bb = column(r, "b_b"), s = column(r, "s"), emax = column(r, "emax"), bp = column(r, "b_prime");
  for (size_t i = 0; i < r.time.size(); ++i) {
    const double t = r.time[i];
    double bb_ref, s_ref, bp_ref;
    if (t <= t_s) {
      bp_ref = B0, bb_ref = (K1 - 1) * B0, s_ref = G * (K1 - 1) * B0;
    } else {
      const double tau = t - t_s;
      bp_ref = B1;
      bb_ref = K1 * B1 - (B1 + (B0 - B1) * std::exp(-tau / T1));
      s_ref = G * (K1 - 1) * B1 + A * std::exp(-tau / T1) + C * std::exp(-tau / T2);
    }
    ASSERT_NEAR(bp[i], bp_ref, 1e-12) << "t=" << t;
    ASSERT_NEAR(bb[i], bb_ref, 1e-6) << "t=" << t;
    ASSERT_NEAR(s[i], s_ref, 1e-6) << "t=" << t;
    ASSERT_NEAR(emax[i], LD - K2 * s_ref, 1e-6) << "t=" << t;  // effector Emax = L1 D0 - K2 S
  }
  // The jump: x1 is continuous, so just after the step B_b = K1 B'_1 - x1(t_s) = K1 B'_1 - B'_0,
  // i.e. B_b moves by K1 (B'_1 - B'_0). The output map at x(t_s) and the new MAP:
  const Baroreflex m(map);
  double x[Baroreflex::NX], out[6];
  m.initial_state(p.data(), x);
  const double u = c.map_b;
  m.observables(t_s, t_s, x, p.data(), &u, out);
  EXPECT_NEAR(out[2] - (K1 - 1) * B0, K1 * D, 1e-14);
  // Settled: after 50 T1 and 20 T2 (t_end - t_s = 200 s) B_b = (K1 - 1) B'_1, S = G (K1 - 1) B'_1.
  EXPECT_NEAR(bb.back(), (K1 - 1) * B1, 1e-8);
  EXPECT_NEAR(s.back(), G * (K1 - 1) * B1, 1e-8);
  // Time constant T1: one T1 after the step the baroreceptor has covered 1 - 1/e of its way.
  const size_t i1 = static_cast<size_t>(std::lround((t_s + T1) / 0.25));
  ASSERT_DOUBLE_EQ(r.time[i1], t_s + T1);
  EXPECT_NEAR((bb[i1] - (K1 * B1 - B0)) / ((K1 - 1) * B1 - (K1 * B1 - B0)), 1 - std::exp(-1.0), 1e-6);
}

INSTANTIATE_TEST_SUITE_P(Model, StepResponse,
                         ::testing::Values(StepCase{"Table41Up", {}, 78, 95},  // thesis Fig 4.4b: ~78 -> 95 mmHg
                                           StepCase{"Table41Down", {}, 130, 100},
                                           StepCase{"OtherGains",
                                                    {"K1=3", "T1=1.5", "T2=6", "G_h=0.8", "G_n=1.25", "K2=0.3",
                                                     "P_mid=100", "k_s=12"},
                                                    90, 120}),
                         [](const auto& info) { return std::string(info.param.label); });

// ---- exact derivatives ----------------------------------------------------------------------

// The dual-number RHS (the integrator's Jacobian and sensitivity RHS) against central
// differences, in every state and parameter, at a non-stationary point.
TEST(BaroreflexModel, DualDerivativesMatchFiniteDifferences) {
  const PiecewiseLinear map{{0, 10}, {95, 95}};
  const Baroreflex m(map);
  const auto p0 = defaults();
  const double x0[Baroreflex::NX] = {0.31, 0.52}, u = 117.0;
  constexpr int N = int(Baroreflex::NX) + int(Baroreflex::NP);
  for (int k = 0; k < N; ++k) {
    Dual<double> x[Baroreflex::NX], p[Baroreflex::NP], dx[Baroreflex::NX];
    for (int i = 0; i < Baroreflex::NX; ++i) x[i] = Dual<double>(x0[i], i == k ? 1.0 : 0.0);
    for (int i = 0; i < Baroreflex::NP; ++i) p[i] = Dual<double>(p0[i], Baroreflex::NX + i == k ? 1.0 : 0.0);
    m.rhs(0.0, 0.0, x, p, &u, dx);
    Dual<double> obs[6];
    m.observables(0.0, 0.0, x, p, &u, obs);
    auto eval = [&](double h, double* f, double* o) {
      double xs[Baroreflex::NX], ps[Baroreflex::NP];
      std::copy(x0, x0 + Baroreflex::NX, xs);
      std::copy(p0.begin(), p0.end(), ps);
      (k < Baroreflex::NX ? xs[k] : ps[k - Baroreflex::NX]) += h;
      m.rhs(0.0, 0.0, xs, ps, &u, f);
      m.observables(0.0, 0.0, xs, ps, &u, o);
    };
    const double base = k < Baroreflex::NX ? x0[k] : p0[k - Baroreflex::NX];
    const double h = 1e-6 * std::max(1.0, std::abs(base));
    double fp[Baroreflex::NX], fm[Baroreflex::NX], op[6], om[6];
    eval(h, fp, op);
    eval(-h, fm, om);
    for (int i = 0; i < Baroreflex::NX; ++i) EXPECT_NEAR(dx[i].d, (fp[i] - fm[i]) / (2 * h), 1e-8) << "k=" << k;
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(obs[i].d, (op[i] - om[i]) / (2 * h), 1e-7) << "k=" << k << " obs " << i;
  }
}

// docs/model.md "Model D": model B's P_mid ... ESV with model B's defaults; "In model D K1 and D0,
// L1 must be positive; in model B they may be zero."
TEST(BaroreflexModel, ModelDTakesModelBsRowsWithPositiveK1D0L1) {
  using cvsid::models::ClosedLoop;
  const auto b = Baroreflex::params();
  const auto d = ClosedLoop::params();
  for (int i = 0; i < Baroreflex::NP; ++i) {
    const cvsid::ParamInfo& rb = b[static_cast<size_t>(i)];
    const cvsid::ParamInfo& rd = d[static_cast<size_t>(ClosedLoop::P_mid + i)];
    EXPECT_STREQ(rd.name, rb.name);
    EXPECT_STREQ(rd.unit, rb.unit);
    EXPECT_EQ(rd.value, rb.value) << rb.name;
  }
  for (const char* n : {"K1", "D0", "L1"}) {
    const cvsid::ParamInfo& rb = b[static_cast<size_t>(cvsid::find_param(b, n))];
    const cvsid::ParamInfo& rd = d[static_cast<size_t>(cvsid::find_param(d, n))];
    EXPECT_NO_THROW(cvsid::check_param(rb, 0.0, "model B")) << n;
    EXPECT_THROW(cvsid::check_param(rd, 0.0, "model D"), cvsid::InputError) << n;
  }
  // The other rows keep model B's rule: a zero sympathetic gain is a valid model D.
  EXPECT_NO_THROW(cvsid::check_param(d[ClosedLoop::K2], 0.0, "model D"));
}

TEST(BaroreflexModel, MapSignalIsDbpPlusAThirdOfThePulse) {
  const std::vector<double> t{0, 60, 120}, sbp{120, 150, 90}, dbp{80, 90, 60};
  const PiecewiseLinear m = cvsid::models::map_signal(t, sbp, dbp);
  EXPECT_DOUBLE_EQ(m.at(0), 80 + 40 / 3.0);
  EXPECT_DOUBLE_EQ(m.at(60), 110);
  EXPECT_DOUBLE_EQ(m.at(30), 0.5 * (80 + 40 / 3.0) + 0.5 * 110);  // linear between readings
  EXPECT_DOUBLE_EQ(m.at(-5), 80 + 40 / 3.0);                      // held before the record
  EXPECT_DOUBLE_EQ(m.at(500), 70);                                // and after it
  EXPECT_THROW(cvsid::models::map_signal(std::vector<double>{0, 0}, std::vector<double>{1, 1}, std::vector<double>{1, 1}),
               cvsid::InputError);
  const PiecewiseLinear one{{0}, {90}};
  EXPECT_THROW(cvsid::models::simulate_baroreflex(defaults(), one, tight()), cvsid::InputError);
}

// ---- the command ----------------------------------------------------------------------------

struct CmdResult {
  int code;
  std::string err;
};

CmdResult cvsid_cmd(const std::string& args, const std::string& tag) {
  const fs::path dir = fs::path(CVSID_BINARY_DIR) / "test_baroreflex";
  fs::create_directories(dir);
  const fs::path err = dir / (tag + ".stderr");
  const std::string cmd = std::string("'") + CVSID_EXE + "' " + args + " 2>'" + err.string() + "'";
  const int st = std::system(cmd.c_str());
  std::ifstream in(err);
  std::stringstream ss;
  ss << in.rdbuf();
  return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, ss.str()};
}

fs::path out_dir() {
  fs::path d = fs::path(CVSID_BINARY_DIR) / "test_baroreflex";
  fs::create_directories(d);
  return d;
}

TEST(BaroreflexCommand, WritesTheOneSecondGridAndPrintsTheRanges) {
  const fs::path bp = fs::path(CVSID_SOURCE_DIR) / "data/sets/thesis/rest.csv";
  const fs::path h5 = out_dir() / "rest.h5";
  const CmdResult r = cvsid_cmd("baroreflex --bp '" + bp.string() + "' --out '" + h5.string() + "'", "ok");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("Emax 1.957-1.994 mmHg/ml"), std::string::npos) << r.err;  // docs/model.md rest range
  const SimulationResult lib = run_series("rest");
  auto f = cvsid::results::File::open(h5.string(), cvsid::results::Mode::ReadOnly);
  EXPECT_EQ(f.read_attr_string("/simulation", "model"), "baroreflex");
  EXPECT_EQ(f.read_attr_int("/simulation", "status"), 0);
  const auto t = f.read_doubles("/simulation/time_s").data;
  ASSERT_EQ(t.size(), 1801u);
  EXPECT_EQ(t.front(), 0.0);
  EXPECT_EQ(t.back(), 1800.0);
  for (const char* name : {"map", "b_prime", "b_b", "s", "emax", "esp"}) {
    const auto col = f.read_doubles(std::string("/simulation/observables/") + name).data;
    const auto ref = column(lib, name);
    ASSERT_EQ(col.size(), ref.size()) << name;
    for (size_t i = 0; i < col.size(); ++i) ASSERT_DOUBLE_EQ(col[i], ref[i]) << name << " t=" << t[i];
  }
  EXPECT_EQ(f.read_strings("/simulation/state_names"), (std::vector<std::string>{"x1", "S"}));
}

TEST(BaroreflexCommand, BadBpFileFailsWithTheReadersMessage) {
  const fs::path bad = out_dir() / "bad_bp.csv";
  {
    std::ofstream o(bad);
    o << "# SBP below DBP on the second reading\ntime_s,sbp_mmHg,dbp_mmHg\n0,120,80\n60,70,85\n";
  }
  std::string msg;
  try {
    cvsid::data::read_bp_readings(bad);
  } catch (const cvsid::InputError& e) {
    msg = e.what();
  }
  ASSERT_NE(msg.find(":4: SBP < DBP"), std::string::npos) << msg;  // the reader names file:line and rule
  const CmdResult r = cvsid_cmd("baroreflex --bp '" + bad.string() + "' --out '" + (out_dir() / "bad.h5").string() + "'", "bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(r.err, "cvsid: error: " + msg + "\n");
}

TEST(BaroreflexCommand, UnknownSetNameIsRejectedNamingIt) {
  const fs::path bp = fs::path(CVSID_SOURCE_DIR) / "data/sets/thesis/tmt.csv";
  const CmdResult r = cvsid_cmd("baroreflex --bp '" + bp.string() + "' --set K3=0.5 --out '" +
                              (out_dir() / "unknown.h5").string() + "'",
                          "unknown");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("unknown parameter 'K3' for model baroreflex"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("P_mid,k_s,K1,T1,G_h,G_n,K2,T2,D0,L1,ESV"), std::string::npos) << r.err;
  const CmdResult neg = cvsid_cmd("baroreflex --bp '" + bp.string() + "' --set T1=-1 --out '" +
                                (out_dir() / "neg.h5").string() + "'",
                            "negative");
  EXPECT_EQ(neg.code, 2);
  EXPECT_NE(neg.err.find("T1=-1 must be > 0"), std::string::npos) << neg.err;
}

}  // namespace
