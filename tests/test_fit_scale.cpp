// Cohort fits at scale: the cohort runner (fitting/cohort_runner.hpp), per-patient commits of
// /fit (results/fit_io.hpp) and `cvsid fit` --resume / --config / signals / MPI (cli/cmd_fit.cpp).
//
// The fits are model C (controller) fits of alpha on readings the engine generated with
// alpha = 12 (so a converged fit returns about 12: the truth of the generator), small enough to
// run in seconds. "Identical" means every /fit dataset bit for bit except wall_s (wall time).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "core/models/controller.hpp"
#include "data/cohort.hpp"
#include "fitting/cohort_runner.hpp"
#include "fitting/fit.hpp"
#include "fitting/fit_job.hpp"
#include "fitting/warm_start.hpp"
#include "results/fit_io.hpp"
#include "tests/test_util.hpp"
#include "results/h5file.hpp"

extern char** environ;

using namespace cvsid;
namespace fs = std::filesystem;
using C = models::Controller;

namespace {

fs::path out_dir() {
  const fs::path d = fs::path(CVSID_BINARY_DIR) / "test_out/fit_scale";
  fs::create_directories(d);
  return d;
}

using test_util::CliRun;
using test_util::slurp;

CvodesOptions tight() {
  CvodesOptions o;
  o.rtol = o.atol = 1e-8;
  return o;
}

const PiecewiseLinear kRef{{0, 100, 10000}, {100, 100, 130}};

std::vector<double> reading_times() {
  std::vector<double> t;
  for (double s = 10; s <= 10000; s += 10) t.push_back(s);
  return t;
}

// Model C readings p_sa(t) for alpha = 12 (the engine is the generator; the fit must find 12).
fitting::Readings truth_readings() {
  const auto times = reading_times();
  auto p = default_params(C::params());
  p[C::alpha] = 12;
  auto gen = fitting::make_controller_problem(kRef, {times, times, times}, tight());
  fitting::Prediction pr;
  EXPECT_TRUE(gen->simulate(p, {}, pr).ok());
  return {times, pr.sbp, pr.sbp};
}

// A cohort directory: ref.csv, meas.csv and patients.csv with the given rows
// ("<id>,<measurements file>").
fs::path write_cohort(const std::string& name, const std::vector<std::pair<std::string, std::string>>& rows) {
  const fs::path dir = out_dir() / name;
  fs::create_directories(dir);
  const fitting::Readings r = truth_readings();
  std::ofstream ref(dir / "ref.csv");
  ref << "time_s,p_ref_mmHg\n";
  for (size_t k = 0; k < kRef.t.size(); ++k) ref << kRef.t[k] << "," << kRef.y[k] << "\n";
  std::ofstream m(dir / "meas.csv");
  m.precision(17);
  m << "time_s,sbp_mmHg,dbp_mmHg\n";
  for (size_t k = 0; k < r.time_s.size(); ++k) m << r.time_s[k] << "," << r.sbp[k] << "," << r.sbp[k] << "\n";
  std::ofstream p(dir / "patients.csv");
  p << "patient_id,age,sex,inputs,measurements,site\n";
  int age = 40;
  for (const auto& [id, meas] : rows) p << id << "," << age++ << ",F,ref.csv," << meas << ",sa\n";
  return dir / "patients.csv";
}

CliRun run_cvsid(const std::string& args, const std::string& prefix = "") { return test_util::run_cvsid(args, out_dir(), prefix); }

// Every dataset below /fit (recursively) of a and b equal bit for bit, except wall_s; the
// traces' messages equal too.
void expect_same_fit(const std::string& a, const std::string& b) {
  using results::File;
  const File fa = File::open(a, results::Mode::ReadOnly), fb = File::open(b, results::Mode::ReadOnly);
  const std::set<std::string> groups{"traces", "profiles", "starts"}, strings{"param_names", "patient_id", "sex", "message", "data_hash"},
      ints{"identifiable", "iterations", "n_simulations", "status", "patient_index"};
  std::vector<std::string> pending{"/fit"};
  size_t compared = 0;
  while (!pending.empty()) {
    const std::string g = pending.back();
    pending.pop_back();
    const auto names = fa.list(g);
    ASSERT_EQ(names, fb.list(g)) << g;
    for (const auto& n : names) {
      const std::string p = g + "/" + n;
      if (groups.count(n) || g == "/fit/traces" || g == "/fit/profiles") {
        pending.push_back(p);
        if (g == "/fit/traces") {
          EXPECT_EQ(fa.read_attr_string(p, "message"), fb.read_attr_string(p, "message")) << p;
        }
        continue;
      }
      if (n == "wall_s") continue;
      ++compared;
      if (strings.count(n)) {
        EXPECT_EQ(fa.read_strings(p), fb.read_strings(p)) << p;
      } else if (ints.count(n)) {
        const auto x = fa.read_ints(p), y = fb.read_ints(p);
        EXPECT_EQ(x.dims, y.dims) << p;
        EXPECT_EQ(x.data, y.data) << p;
      } else {
        const auto x = fa.read_doubles(p), y = fb.read_doubles(p);
        ASSERT_EQ(x.dims, y.dims) << p;
        EXPECT_EQ(std::memcmp(x.data.data(), y.data.data(), x.data.size() * sizeof(double)), 0) << p << " differs bitwise";
      }
    }
  }
  EXPECT_GT(compared, 20u);
  EXPECT_EQ(fa.read_root_info().config, fb.read_root_info().config);
}

// The committed rows of a file another process is writing (0 while it cannot be read yet).
size_t committed(const std::string& path) {
  try {
    const auto f = results::File::open(path, results::Mode::ReadOnly);
    const auto s = f.read_ints("/fit/status").data;
    return static_cast<size_t>(std::count_if(s.begin(), s.end(), [](auto v) { return v >= 0; }));
  } catch (const std::exception&) {
    return 0;
  }
}

// Starts `cvsid args...` and sends `sig` once `path` has at least `rows` committed patients.
// Returns the wait status; fails the test if the child ended on its own first.
int interrupt_after(const std::vector<std::string>& args, const std::string& path, size_t rows, int sig, const fs::path& err) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<std::string> all{CVSID_EXE};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = 0;
  EXPECT_EQ(posix_spawn(&pid, CVSID_EXE, &fa, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&fa);
  int status = 0;
  for (auto t0 = std::chrono::steady_clock::now(); std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120);) {
    if (committed(path) >= rows) break;
    if (waitpid(pid, &status, WNOHANG) == pid) {
      ADD_FAILURE() << "the child ended before it could be interrupted: " << slurp(err);
      return status;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_EQ(kill(pid, sig), 0);
  EXPECT_EQ(waitpid(pid, &status, 0), pid);
  return status;
}

}  // namespace

// ---- the runner -----------------------------------------------------------------------------

// Every handed-out index is fitted once and delivered on the calling thread, whatever order the
// workers finish in (costs differ 10x).
TEST(CohortRunner, EveryPatientOnceDeliveredOnTheCallingThread) {
  std::vector<size_t> pending{0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11};
  std::vector<int> seen(12, 0);
  const auto caller = std::this_thread::get_id();
  bool all_on_caller = true;
  fitting::LocalSource src(pending, [&](size_t i, fitting::FitResult&& r) {
    ++seen[i];
    all_on_caller = all_on_caller && std::this_thread::get_id() == caller;
    EXPECT_EQ(r.summary.iterations, static_cast<int>(10 * i));
  });
  const auto out = fitting::run_cohort(src, 3, [](size_t i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(i % 3 == 0 ? 20 : 2));
    fitting::FitResult r;
    r.summary.iterations = static_cast<int>(10 * i);
    return r;
  });
  EXPECT_EQ(out.fitted, 12u);
  EXPECT_FALSE(out.interrupted);
  EXPECT_EQ(seen, std::vector<int>(12, 1));
  EXPECT_TRUE(all_on_caller);
}

// A result survives serialize/deserialize bit for bit (what an MPI rank sends to the lead).
TEST(CohortRunner, SerializeRoundTripIsExact) {
  fitting::FitResult r;
  r.summary.status = cvsid::FitStatus::NotConverged;
  r.summary.termination = "NO_CONVERGENCE";
  r.summary.message = "a message, with \"quotes\"";
  r.summary.usable = true;
  r.summary.iterations = 7;
  r.summary.simulations = 1234567890123;
  r.summary.wall_s = 0.1;
  r.summary.cost = 1.0 / 3.0;
  r.summary.rmse_mmHg = std::nextafter(2.0, 3.0);
  r.estimate = {1.5, std::numeric_limits<double>::quiet_NaN()};
  r.covariance = {1, 2, 3, 4};
  r.identifiable = {1, 0};
  r.profile_value = {{1, 2, 3}, {4, 5, 6}};
  r.profile_chi2 = {{0, 1, 2}, {3, 4, 5}};
  r.starts.push_back({{1, 2}, {3, 4}, 0.25, 9, cvsid::FitStatus::Converged});
  r.data = {{1, 2}, {100, 101}, {80, 81}};
  r.sbp_model = {99, 100};
  const std::vector<char> b = fitting::serialize(42, r);
  size_t i = 0;
  const fitting::FitResult back = fitting::deserialize(b.data(), b.size(), i);
  EXPECT_EQ(i, 42u);
  EXPECT_EQ(fitting::serialize(42, back), b);  // every field, NaN payloads included
  EXPECT_EQ(back.summary.message, r.summary.message);
  EXPECT_EQ(back.starts.size(), 1u);
  EXPECT_THROW(fitting::deserialize(b.data(), b.size() - 1, i), std::runtime_error);
}

// A patient whose data file is missing, one whose integration fails (an integrator allowed one
// step) and one whose problem throws all get status-2 rows with their reason; the others are
// fitted (alpha = 12, the generator's value) and committed.
TEST(CohortRunner, FailingPatientsGetStatusRowsAndTheOthersFinish) {
  const fs::path manifest = write_cohort("failures", {{"G1", "meas.csv"}, {"M", "missing.csv"}, {"I", "meas.csv"},
                                                      {"T", "meas.csv"}, {"G2", "meas.csv"}});
  const data::Cohort cohort = data::read_cohort(manifest);
  fitting::FitOptions fo;
  fo.free = {C::alpha};
  fo.multistart = 2;
  CvodesOptions one_step = tight();
  one_step.max_steps = 1;
  fitting::CohortJob job;
  job.n = cohort.patients.size();
  job.p0 = [](size_t) { return default_params(C::params()); };
  job.sigma = [](size_t) { return std::numeric_limits<double>::quiet_NaN(); };
  job.make = [&](size_t i) -> std::unique_ptr<fitting::Problem> {
    const std::string& id = cohort.patients[i].id;
    if (id == "T") throw std::runtime_error("patient T: thrown on purpose");
    return fitting::make_controller_problem(cohort.patients[i], id == "I" ? one_step : tight(), INFINITY);
  };
  results::FitLayout l;
  l.model = "controller";
  l.site = "sa";
  l.param_names = {"alpha"};
  for (const auto& p : cohort.patients) {
    l.patient_id.push_back(p.id);
    l.age.push_back(p.age);
    l.sex.push_back("F");
    l.data_hash.push_back("-");
  }
  l.starts = 2;
  const std::string path = (out_dir() / "failures.h5").string();
  {
    auto f = results::File::create(path, {"test", "test", "", {}});
    results::create_fit(f, l);
    fitting::LocalSource src({0, 1, 2, 3, 4}, [&](size_t i, fitting::FitResult&& r) { results::commit_fit_patient(f, l, i, fitting::fit_row(std::move(r))); });
    EXPECT_EQ(fitting::run_cohort(src, 2, [&](size_t i) { return fitting::fit_one(job, fo, i); }).fitted, 5u);
    results::finish_fit(f, l);
  }
  const auto f = results::File::open(path, results::Mode::ReadOnly);
  const auto status = f.read_ints("/fit/status").data;
  EXPECT_EQ(status, (std::vector<std::int64_t>{0, 2, 2, 2, 0}));
  const auto msg = f.read_strings("/fit/message");
  EXPECT_NE(msg[1].find("missing.csv"), std::string::npos) << msg[1];
  EXPECT_NE(msg[2].find("simulation at the start failed"), std::string::npos) << msg[2];
  EXPECT_EQ(msg[3], "patient T: thrown on purpose");
  const auto est = f.read_doubles("/fit/estimate").data;
  EXPECT_NEAR(est[0], 12.0, 12.0 * 1e-4);
  EXPECT_NEAR(est[4], 12.0, 12.0 * 1e-4);
  EXPECT_TRUE(std::isnan(est[1]) && std::isnan(est[2]) && std::isnan(est[3]));
  // Starts: two per patient, both run for the fitted ones, none for those failing before.
  EXPECT_EQ(f.read_ints("/fit/starts/patient_index").data, (std::vector<std::int64_t>{0, 0, 1, 1, 2, 2, 3, 3, 4, 4}));
  const auto sst = f.read_ints("/fit/starts/status").data;
  EXPECT_EQ(sst[0], 0);
  EXPECT_EQ(sst[1], 0);
  for (int k = 2; k < 8; ++k) EXPECT_EQ(sst[k], -1) << k;
  const auto cost = f.read_doubles("/fit/starts/cost").data, end = f.read_doubles("/fit/starts/end").data;
  EXPECT_NEAR(end[0], 12.0, 12.0 * 1e-4);
  EXPECT_NEAR(end[1], 12.0, 12.0 * 1e-4);
  // The same cost, summed by Ceres and by the fit's own final evaluation (summation order).
  EXPECT_NEAR(std::min(cost[0], cost[1]), f.read_doubles("/fit/cost").data[0], 1e-12 * f.read_doubles("/fit/cost").data[0]);
}

// ---- parallel starts within a patient --------------------------------------------------------

// A problem that records the threads simulating it. From the third simulation on (the first run
// and the first start's first run are done by then) a call waits up to 10 s for a second thread
// to have simulated, so a fit given a spare thread certainly runs starts on two threads.
class ThreadRecorder final : public fitting::Problem {
 public:
  explicit ThreadRecorder(std::unique_ptr<fitting::Problem> p) : p_(std::move(p)) { data_ = p_->data(); }
  std::span<const ParamInfo> params() const override { return p_->params(); }
  std::string model_name() const override { return p_->model_name(); }
  bool derivatives_free() const override { return p_->derivatives_free(); }
  SimOutcome simulate(std::span<const double> p, const std::vector<int>& sens, fitting::Prediction& out,
                      const fitting::RunSettings& run) const override {
    {
      std::unique_lock lk(mu_);
      ids_.insert(std::this_thread::get_id());
      cv_.notify_all();
      if (++calls_ > 2) cv_.wait_for(lk, std::chrono::seconds(10), [&] { return ids_.size() >= 2; });
    }
    return p_->simulate(p, sens, out, run);
  }
  size_t threads() const {
    std::lock_guard lk(mu_);
    return ids_.size();
  }

 private:
  std::unique_ptr<fitting::Problem> p_;
  mutable std::mutex mu_;
  mutable std::condition_variable cv_;
  mutable std::set<std::thread::id> ids_;
  mutable int calls_ = 0;
};

// A fit with two spare threads runs its 4 starts on more than one thread and returns the
// result of the fit without them bit for bit (every field but the wall time), every start in
// start order; the threads are given back.
TEST(FitParallelStarts, SpareThreadsGiveTheSequentialResult) {
  fitting::Readings r = truth_readings();
  r.dbp.assign(r.time_s.size(), NAN);  // model C has one reading per time (fitting/problem.hpp)
  fitting::FitOptions fo;
  fo.free = {C::alpha};
  fo.multistart = 4;
  const auto p0 = default_params(C::params());
  auto seq = fitting::fit_patient(*fitting::make_controller_problem(kRef, r, tight()), p0, NAN, fo, 3);
  ThreadRecorder rec(fitting::make_controller_problem(kRef, r, tight()));
  fitting::SpareThreads spare;
  spare.give(2);
  auto par = fitting::fit_patient(rec, p0, NAN, fo, 3, &spare);
  ASSERT_EQ(seq.summary.status, cvsid::FitStatus::Converged) << seq.summary.message;
  EXPECT_GE(rec.threads(), 2u);
  EXPECT_EQ(spare.free(), 2);
  ASSERT_EQ(par.starts.size(), 4u);
  EXPECT_NEAR(par.estimate[0], 12.0, 12.0 * 1e-4);  // the generator's alpha
  seq.summary.wall_s = par.summary.wall_s = 0;
  EXPECT_EQ(fitting::serialize(3, seq), fitting::serialize(3, par));
}

// The runner lends a worker that has no patient left to the patients still in flight, and only
// then: the first two of three patients on two threads find no spare thread, the third finds
// the one freed when another finished; patients plus borrowed threads never exceed the two.
TEST(FitParallelStarts, RunnerLendsIdleWorkersInTheTailOnly) {
  std::mutex mu;
  int busy = 0, most = 0;
  std::vector<int> borrowed(3, -1);
  auto enter = [&](int n) {
    std::lock_guard lk(mu);
    busy += n;
    most = std::max(most, busy);
  };
  fitting::LocalSource src({0, 1, 2}, [](size_t, fitting::FitResult&&) {});
  const auto out = fitting::run_cohort(src, 2, [&](size_t i, fitting::SpareThreads& spare) {
    enter(1);
    int got = 0;
    if (i < 2) {
      got = spare.take(1);
      std::this_thread::sleep_for(std::chrono::milliseconds(i == 0 ? 50 : 200));
    } else {  // handed out after patient 0 finished: its worker is spare once the source is empty
      for (int k = 0; k < 1000 && got == 0; ++k) {
        got = spare.take(1);
        if (got == 0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
    }
    enter(got);
    borrowed[i] = got;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    enter(-1 - got);
    spare.give(got);
    return fitting::FitResult{};
  });
  EXPECT_EQ(out.fitted, 3u);
  EXPECT_EQ(borrowed, (std::vector<int>{0, 0, 1}));
  EXPECT_LE(most, 2);
}

// ---- warm starts from pilots (fitting/warm_start.hpp) ----------------------------------------

// Per free parameter the median over the pilots that converged with finite estimates (odd
// count: the middle value; even: the mean of the two middle ones); rows after the pilots and the
// fixed parameters are untouched; no converged pilot: none.
TEST(FitWarmStart, PilotStartIsTheMedianOfTheConvergedPilots) {
  const std::vector<double> p0{1, 2, 3};
  const std::vector<int> free{0, 2};
  // rows of (p0, p2): converged, converged, converged with a NaN, not converged, converged (a 5th patient)
  const std::vector<double> est{4, 10, 6, 30, 5, NAN, 100, 100, 7, 7};
  const auto even = fitting::pilot_start(p0, free, est, {0, 0, 0, 1, 0}, 4);
  ASSERT_TRUE(even);
  EXPECT_EQ(*even, (std::vector<double>{5, 2, 20}));  // (4 + 6) / 2, (10 + 30) / 2
  const std::vector<double> est3{4, 10, 8, 30, 6, 20};
  EXPECT_EQ(*fitting::pilot_start(p0, free, est3, {0, 0, 0}, 3), (std::vector<double>{6, 2, 20}));
  EXPECT_EQ(*fitting::pilot_start(p0, free, est3, {0, 0, 0}, 1), (std::vector<double>{4, 2, 10}));
  EXPECT_FALSE(fitting::pilot_start(p0, free, est, {2, 1, 2, 1, 0}, 4));
}

// Pilots first, then the others, each in manifest order; two phases even when one is empty.
TEST(FitWarmStart, PhasesArePilotsThenTheOthers) {
  using V = std::vector<std::vector<size_t>>;
  EXPECT_EQ(fitting::pilot_phases({1, 3, 4, 6}, 4), (V{{1, 3}, {4, 6}}));
  EXPECT_EQ(fitting::pilot_phases({3, 4}, 2), (V{{}, {3, 4}}));
  EXPECT_EQ(fitting::pilot_phases({1, 3, 4, 6}, 0), (V{{1, 3, 4, 6}}));
}

// ---- `cvsid fit` end to end ------------------------------------------------------------------

const std::vector<std::pair<std::string, std::string>> kFour{{"A", "meas.csv"}, {"B", "meas.csv"}, {"C", "meas.csv"}, {"D", "meas.csv"}};

std::vector<std::string> fit_args(const fs::path& manifest, const std::string& out) {
  return {"fit", "--cohort", manifest.string(), "--model", "controller", "--free", "alpha", "--multistart", "3",
          "--rtol", "1e-8", "--atol", "1e-8", "--out", out};
}
std::string joined(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& a : v) s += "'" + a + "' ";
  return s;
}

// SIGTERM after the first commit (exit 143, a line saying how to resume), SIGKILL after the
// second, --resume twice: the final file equals an uninterrupted run's; then a resume with
// another free set is refused naming it, and a complete file is not refitted.
TEST(FitResume, KilledRunResumesToTheUninterruptedResult) {
  const fs::path manifest = write_cohort("resume", kFour);
  const std::string ref = (out_dir() / "resume_ref.h5").string(), out = (out_dir() / "resume.h5").string();
  const std::string part = out + ".part";
  fs::remove(out), fs::remove(part);
  const CliRun r0 = run_cvsid(joined(fit_args(manifest, ref)));
  ASSERT_EQ(r0.status, 0) << r0.err;
  EXPECT_FALSE(fs::exists(ref + ".part"));

  auto args = fit_args(manifest, out);
  const fs::path err1 = out_dir() / "resume_term.txt";
  const int w1 = interrupt_after(args, part, 1, SIGTERM, err1);
  ASSERT_TRUE(WIFEXITED(w1)) << slurp(err1);
  EXPECT_EQ(WEXITSTATUS(w1), 143);
  EXPECT_NE(slurp(err1).find("continue with:"), std::string::npos) << slurp(err1);
  EXPECT_NE(slurp(err1).find("--resume"), std::string::npos) << slurp(err1);
  EXPECT_FALSE(fs::exists(out));
  const size_t after_term = committed(part);
  EXPECT_GE(after_term, 1u);

  args.push_back("--resume");
  const fs::path err2 = out_dir() / "resume_kill.txt";
  const int w2 = interrupt_after(args, part, std::max<size_t>(2, after_term + 1), SIGKILL, err2);
  ASSERT_TRUE(WIFSIGNALED(w2)) << slurp(err2);
  const size_t after_kill = committed(part);
  EXPECT_GE(after_kill, 2u);
  EXPECT_LT(after_kill, 4u);
  {  // the killed file opens and its committed rows are complete (trace and estimate written)
    const auto f = results::File::open(part, results::Mode::ReadOnly);
    const auto s = f.read_ints("/fit/status").data;
    const auto est = f.read_doubles("/fit/estimate").data;
    for (size_t i = 0; i < 4; ++i)
      if (s[i] >= 0) {
        EXPECT_NEAR(est[i], 12.0, 12.0 * 1e-4) << i;
        EXPECT_TRUE(f.exists("/fit/traces/" + std::string(1, static_cast<char>('A' + i)) + "/sbp_model"));
      }
  }

  // Another free set: refused, naming the setting, the part file untouched.
  const CliRun bad = run_cvsid("--threads 2 fit --cohort '" + manifest.string() +
                               "' --model controller --free alpha,R_c --multistart 3 --rtol 1e-8 --atol 1e-8 --out '" +
                               out + "' --resume");
  EXPECT_EQ(bad.status, 2) << bad.err;
  EXPECT_NE(bad.err.find("--resume: settings differ"), std::string::npos) << bad.err;
  EXPECT_NE(bad.err.find("free (file: \"alpha\", now: \"alpha,R_c\")"), std::string::npos) << bad.err;
  EXPECT_EQ(committed(part), after_kill);

  const CliRun r3 = run_cvsid("--threads 2 " + joined(args));
  ASSERT_EQ(r3.status, 0) << r3.err;
  EXPECT_NE(r3.err.find("resuming: " + std::to_string(after_kill) + " done"), std::string::npos) << r3.err;
  EXPECT_FALSE(fs::exists(part));
  expect_same_fit(ref, out);

  const CliRun r4 = run_cvsid(joined(args));
  EXPECT_EQ(r4.status, 0) << r4.err;
  EXPECT_NE(r4.err.find("is complete, nothing to do"), std::string::npos) << r4.err;
}

// One patient with 3 starts: with --threads 2 its starts run on two threads (the second worker
// has no patient); the file equals the one-thread file, /fit/starts included.
TEST(FitParallelStarts, OnePatientOneOrTwoThreadsSameFile) {
  const fs::path manifest = write_cohort("one_patient", {{"A", "meas.csv"}});
  const std::string one = (out_dir() / "one_patient_1.h5").string(), two = (out_dir() / "one_patient_2.h5").string();
  const CliRun r1 = run_cvsid("--threads 1 " + joined(fit_args(manifest, one)));
  ASSERT_EQ(r1.status, 0) << r1.err;
  const CliRun r2 = run_cvsid("--threads 2 " + joined(fit_args(manifest, two)));
  ASSERT_EQ(r2.status, 0) << r2.err;
  expect_same_fit(one, two);
  const auto f = results::File::open(two, results::Mode::ReadOnly);
  EXPECT_EQ(f.read_ints("/fit/starts/patient_index").data, (std::vector<std::int64_t>{0, 0, 0}));
  EXPECT_NE(f.read_root_info().config.find("warm_start = \"none\""), std::string::npos);  // every setting recorded
}

// --warm-start pilot:2 with one start per patient: patients C and D start from the mean of A's and
// B's estimates (the median of two), recorded in /fit/starts/start, and need fewer simulations
// than the pilots, which start at the defaults; 1 and 2 threads give the same file; a bad value
// is refused naming the flag.
TEST(FitWarmStart, OthersStartFromThePilotsMedian) {
  const fs::path manifest = write_cohort("warm", kFour);
  const std::string one = (out_dir() / "warm_1.h5").string(), two = (out_dir() / "warm_2.h5").string();
  auto args = fit_args(manifest, one);
  args[8] = "1";  // one start
  args.insert(args.end() - 2, {"--warm-start", "pilot:2"});
  const CliRun r1 = run_cvsid("--threads 1 " + joined(args));
  ASSERT_EQ(r1.status, 0) << r1.err;
  args.back() = two;
  const CliRun r2 = run_cvsid("--threads 2 " + joined(args));
  ASSERT_EQ(r2.status, 0) << r2.err;
  expect_same_fit(one, two);
  const auto f = results::File::open(one, results::Mode::ReadOnly);
  const auto est = f.read_doubles("/fit/estimate").data, start = f.read_doubles("/fit/starts/start").data;
  const auto sims = f.read_ints("/fit/n_simulations").data;
  ASSERT_EQ(start.size(), 4u);
  const double alpha0 = default_params(C::params())[C::alpha];
  EXPECT_NEAR(start[0], alpha0, 1e-12 * alpha0);
  EXPECT_NEAR(start[1], alpha0, 1e-12 * alpha0);
  for (size_t i : {2, 3}) {
    EXPECT_NEAR(start[i], 0.5 * (est[0] + est[1]), 1e-12 * est[0]) << i;
    EXPECT_NEAR(est[i], 12.0, 12.0 * 1e-4) << i;  // the generator's alpha
    EXPECT_LT(sims[i], std::min(sims[0], sims[1])) << i;
  }
  EXPECT_NE(f.read_root_info().config.find("warm_start = \"pilot:2\""), std::string::npos);
  const CliRun bad = run_cvsid("fit --cohort '" + manifest.string() + "' --model controller --free alpha --warm-start pilot:0 --out '" + two + "'");
  EXPECT_EQ(bad.status, 2);
  EXPECT_NE(bad.err.find("--warm-start: pilot:0: must be none, pilot or pilot:N"), std::string::npos) << bad.err;
}

// Killed after the first pilot's commit and resumed: the file equals an uninterrupted run's (the
// median comes from the pilots in the file, whichever run fitted them).
TEST(FitWarmStart, KilledDuringThePilotsResumesToTheUninterruptedResult) {
  const fs::path manifest = write_cohort("warm_resume", kFour);
  const std::string ref = (out_dir() / "warm_resume_ref.h5").string(), out = (out_dir() / "warm_resume.h5").string();
  fs::remove(out), fs::remove(out + ".part");
  auto args = fit_args(manifest, ref);
  args.insert(args.end() - 2, {"--warm-start", "pilot:2"});
  const CliRun r0 = run_cvsid(joined(args));
  ASSERT_EQ(r0.status, 0) << r0.err;
  args.back() = out;
  const fs::path err = out_dir() / "warm_resume_kill.txt";
  const int w = interrupt_after(args, out + ".part", 1, SIGKILL, err);
  ASSERT_TRUE(WIFSIGNALED(w)) << slurp(err);
  EXPECT_LT(committed(out + ".part"), 4u);
  args.push_back("--resume");
  const CliRun r1 = run_cvsid("--threads 2 " + joined(args));
  ASSERT_EQ(r1.status, 0) << r1.err;
  expect_same_fit(ref, out);
}

// A changed data file refuses a resume naming the patient.
TEST(FitResume, ChangedDataFileIsRefused) {
  const fs::path manifest = write_cohort("changed", {{"A", "meas.csv"}, {"B", "meas_b.csv"}});
  fs::copy_file(manifest.parent_path() / "meas.csv", manifest.parent_path() / "meas_b.csv", fs::copy_options::overwrite_existing);
  const std::string out = (out_dir() / "changed.h5").string();
  auto args = fit_args(manifest, out);
  args[8] = "1";  // one start
  ASSERT_EQ(run_cvsid(joined(args)).status, 0);
  fs::rename(out, out + ".part");  // as if killed before the rename
  std::ofstream(manifest.parent_path() / "meas_b.csv", std::ios::app) << "3000,120,120\n";
  args.push_back("--resume");
  const CliRun r = run_cvsid(joined(args));
  EXPECT_EQ(r.status, 2) << r.err;
  EXPECT_NE(r.err.find("the data files of patient B changed"), std::string::npos) << r.err;
}

// --config fit.toml gives the file of the same flags; the resolved configuration recorded in
// the file reruns it exactly; a flag overrides the file's value.
TEST(FitConfig, TomlEqualsFlagsAndTheRecordedConfigReruns) {
  const fs::path manifest = write_cohort("config", {{"A", "meas.csv"}, {"B", "meas.csv"}});
  const std::string flags = (out_dir() / "config_flags.h5").string(), toml = (out_dir() / "config_toml.h5").string(),
                    again = (out_dir() / "config_again.h5").string();
  const CliRun r0 = run_cvsid(joined(fit_args(manifest, flags)) + " --bounds alpha=1:100");
  ASSERT_EQ(r0.status, 0) << r0.err;
  const fs::path cfg = out_dir() / "fit.toml";
  std::ofstream(cfg) << "cohort = \"" << manifest.string() << "\"\nmodel = \"controller\"\nfree = [\"alpha\"]\n"
                     << "multistart = 3\nrtol = 1e-8\natol = 1e-8\nmax_iterations = 7\n[bounds]\nalpha = [1, 100]\n";
  const CliRun r1 = run_cvsid("fit --config '" + cfg.string() + "' --max-iterations 50 --out '" + toml + "'");
  ASSERT_EQ(r1.status, 0) << r1.err;
  expect_same_fit(flags, toml);
  const fs::path recorded = out_dir() / "recorded.toml";
  std::ofstream(recorded) << results::File::open(toml, results::Mode::ReadOnly).read_root_info().config;
  const CliRun r2 = run_cvsid("fit --config '" + recorded.string() + "' --out '" + again + "'");
  ASSERT_EQ(r2.status, 0) << r2.err;
  expect_same_fit(flags, again);
  std::ofstream(cfg) << "multistrat = 2\n";
  const CliRun bad = run_cvsid("fit --config '" + cfg.string() + "' --out '" + again + "'");
  EXPECT_EQ(bad.status, 2);
  EXPECT_NE(bad.err.find("multistrat: unknown key"), std::string::npos) << bad.err;
}

#ifdef CVSID_MPIEXEC
// `mpirun -np 2` with 2 threads per rank (rank 0 hands out patients and writes) gives the file of
// a single process with one thread.
TEST(FitMpi, TwoRanksGiveTheSingleProcessFile) {
  const fs::path manifest = write_cohort("mpi", kFour);
  const std::string one = (out_dir() / "mpi_one.h5").string(), two = (out_dir() / "mpi_two.h5").string();
  const CliRun r1 = run_cvsid(joined(fit_args(manifest, one)));
  ASSERT_EQ(r1.status, 0) << r1.err;
  const CliRun r2 = run_cvsid("--threads 2 " + joined(fit_args(manifest, two)),
                              std::string("'") + CVSID_MPIEXEC + "' --allow-run-as-root --oversubscribe -np 2");
  ASSERT_EQ(r2.status, 0) << r2.err;
  EXPECT_NE(r2.err.find("2 thread(s) x 2 MPI ranks"), std::string::npos) << r2.err;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(r2.err, m, std::regex(R"(fitted (\d) patients on rank 0, (\d) on the other ranks)"))) << r2.err;
  EXPECT_EQ(std::stoi(m[1]) + std::stoi(m[2]), 4);
  EXPECT_GT(std::stoi(m[2]), 0) << "rank 1 fitted no patient: the test did not exercise the hand-out";
  expect_same_fit(one, two);
}

// --warm-start on 2 ranks: the pilots first on both ranks, then the others from their median,
// which rank 0 sends to rank 1; the file equals the single process's.
TEST(FitMpi, TwoRanksWithWarmStartGiveTheSingleProcessFile) {
  const fs::path manifest = write_cohort("mpi_warm", kFour);
  const std::string one = (out_dir() / "mpi_warm_one.h5").string(), two = (out_dir() / "mpi_warm_two.h5").string();
  auto args = fit_args(manifest, one);
  args[8] = "1";
  args.insert(args.end() - 2, {"--warm-start", "pilot:2"});
  const CliRun r1 = run_cvsid(joined(args));
  ASSERT_EQ(r1.status, 0) << r1.err;
  args.back() = two;
  const CliRun r2 = run_cvsid("--threads 2 " + joined(args),
                              std::string("'") + CVSID_MPIEXEC + "' --allow-run-as-root --oversubscribe -np 2");
  ASSERT_EQ(r2.status, 0) << r2.err;
  expect_same_fit(one, two);
}
#endif
