#include "fitting/cohort_runner.hpp"

#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <deque>
#include <exception>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <thread>

#include "base/format.hpp"
#include "fitting/bytes.hpp"

namespace cvsid::fitting {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double seconds_now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// State shared by the calling thread and the workers; owned jointly, so detached workers
// (interruption) never outlive it.
struct Shared {
  std::function<FitResult(std::size_t, SpareThreads&)> fit;
  SpareThreads spare;
  std::mutex mu;
  std::condition_variable work_cv, done_cv;
  std::deque<std::size_t> work;
  std::deque<std::pair<std::size_t, FitResult>> done;
  std::exception_ptr error;  // the first exception a fit let escape
  bool closing = false;
};

void worker(std::shared_ptr<Shared> s) {
  for (;;) {
    std::size_t i = 0;
    {
      std::unique_lock lk(s->mu);
      s->work_cv.wait(lk, [&] { return s->closing || !s->work.empty(); });
      if (s->work.empty()) return;
      i = s->work.front();
      s->work.pop_front();
    }
    FitResult r;
    std::exception_ptr e;
    try {
      r = s->fit(i, s->spare);
    } catch (...) {
      e = std::current_exception();
    }
    std::lock_guard lk(s->mu);
    if (e && !s->error) s->error = e;
    s->done.emplace_back(i, std::move(r));
    s->done_cv.notify_one();
  }
}
}  // namespace

FitResult failed_result(const FitOptions& opt, const std::string& message, double wall_s) {
  FitResult r;
  r.summary.status = FitStatus::Failed;
  r.summary.termination = "FAILURE";
  r.summary.message = message;
  r.summary.wall_s = wall_s;
  const std::size_t P = opt.free.size();
  r.estimate.assign(P, kNaN);
  r.std_error = r.ci95_low = r.ci95_high = r.estimate;
  r.covariance.assign(P * P, kNaN);
  r.correlation = r.covariance;
  r.identifiable.assign(P, 0);
  if (opt.profile) {
    r.profile_value.assign(P, std::vector<double>(2 * opt.profile_points + 1, kNaN));
    r.profile_chi2 = r.profile_value;
  }
  return r;
}

FitResult fit_one(const CohortJob& job, const FitOptions& opt, std::size_t i, SpareThreads* spare) {
  const double t0 = seconds_now();
  try {
    const auto problem = job.make(i);
    return fit_patient(*problem, job.p0(i), job.sigma(i), opt, static_cast<unsigned long>(i), spare);
  } catch (const std::exception& e) {
    return failed_result(opt, e.what(), seconds_now() - t0);
  } catch (...) {
    return failed_result(opt, "unknown exception", seconds_now() - t0);
  }
}

CohortOutcome run_cohort(WorkSource& src, int threads, std::function<FitResult(std::size_t)> fit,
                         const std::atomic<bool>* stop) {
  return run_cohort(
      src, threads, [fit = std::move(fit)](std::size_t i, SpareThreads&) { return fit(i); }, stop);
}

CohortOutcome run_cohort(WorkSource& src, int threads, std::function<FitResult(std::size_t, SpareThreads&)> fit,
                         const std::atomic<bool>* stop) {
  auto s = std::make_shared<Shared>();
  s->fit = std::move(fit);
  std::vector<std::thread> pool;
  const int T = std::max(1, threads);
  for (int k = 0; k < T; ++k) pool.emplace_back(worker, s);
  auto close = [&](bool wait) {
    {
      std::lock_guard lk(s->mu);
      s->closing = true;
      s->work.clear();
    }
    s->work_cv.notify_all();
    for (auto& t : pool) wait ? t.join() : t.detach();
  };
  CohortOutcome out;
  try {
    std::size_t in_flight = 0;
    bool exhausted = false, finished = false, others = false;
    std::deque<std::pair<std::size_t, FitResult>> ready;
    for (;;) {
      if (stop && stop->load()) {
        out.interrupted = true;
        close(false);
        return out;
      }
      while (!exhausted && in_flight < static_cast<std::size_t>(T)) {
        const std::optional<std::size_t> i = src.next();
        if (!i) {
          exhausted = true;
          s->spare.give(T - static_cast<int>(in_flight));  // the workers that will get no patient
          break;
        }
        {
          std::lock_guard lk(s->mu);
          s->work.push_back(*i);
        }
        s->work_cv.notify_one();
        ++in_flight;
      }
      {
        std::unique_lock lk(s->mu);
        // A lead answers the other processes between waits: short waits keep their requests quick.
        if (in_flight > 0)
          s->done_cv.wait_for(lk, std::chrono::milliseconds(others ? 1 : 20), [&] { return !s->done.empty(); });
        if (s->error) std::rethrow_exception(s->error);
        ready.swap(s->done);
      }
      for (auto& [i, r] : ready) {
        src.deliver(i, std::move(r));
        --in_flight;
        ++out.fitted;
        if (exhausted) s->spare.give(1);  // its worker gets no other patient
      }
      ready.clear();
      if (exhausted && in_flight == 0 && !finished) {
        src.finish();
        finished = true;
      }
      others = src.serve();
      if (finished && !others) break;
      if (in_flight == 0 && others) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  } catch (...) {
    close(true);
    throw;
  }
  close(true);
  return out;
}

Progress::Progress(std::string what, std::size_t total, std::size_t already, double min_interval_s)
    : what_(std::move(what)), total_(total), already_(already), done_(already), min_interval_s_(min_interval_s),
      start_s_(seconds_now()), last_s_(-INFINITY) {}

void Progress::done_one() {
  ++done_;
  const double now = seconds_now();
  if (now - last_s_ < min_interval_s_ && done_ < total_) return;
  last_s_ = now;
  const double el = now - start_s_, rate = static_cast<double>(done_ - already_) / el;
  std::fprintf(stderr, "%s: %zu/%zu patients done (%.1f%%), elapsed %s, ETA %s\n", what_.c_str(), done_, total_,
               100.0 * static_cast<double>(done_) / static_cast<double>(total_), clock_time(el).c_str(),
               clock_time(static_cast<double>(total_ - done_) / rate).c_str());
}

// ---- serialization: a flat little-endian record of the fields in declaration order


std::vector<char> serialize(std::size_t index, const FitResult& r) {
  ByteWriter w;
  w.pod<std::uint64_t>(index);
  const FitSummary& S = r.summary;
  w.pod<std::int32_t>(static_cast<std::int32_t>(S.status));
  w.str(S.termination);
  w.str(S.message);
  w.pod<std::uint8_t>(S.usable);
  w.pod<std::int32_t>(S.iterations);
  w.pod<std::int64_t>(S.simulations);
  w.pod(S.wall_s), w.pod(S.cost), w.pod(S.rmse_mmHg), w.pod(S.noise_var);
  w.pod<std::int32_t>(S.n_residuals);
  w.pod<std::uint64_t>(r.starts.size());
  for (const StartRecord& st : r.starts) {
    w.vec(st.start), w.vec(st.end), w.pod(st.cost);
    w.pod<std::int32_t>(st.iterations), w.pod<std::int32_t>(static_cast<std::int32_t>(st.status));
  }
  for (const auto* v : {&r.estimate, &r.std_error, &r.ci95_low, &r.ci95_high, &r.covariance, &r.correlation}) w.vec(*v);
  w.pod<std::uint64_t>(r.identifiable.size());
  for (int v : r.identifiable) w.pod<std::int32_t>(v);
  for (const auto* pv : {&r.profile_value, &r.profile_chi2}) {
    w.pod<std::uint64_t>(pv->size());
    for (const auto& v : *pv) w.vec(v);
  }
  for (const auto* v : {&r.data.time_s, &r.data.sbp, &r.data.dbp, &r.sbp_model, &r.dbp_model}) w.vec(*v);
  return std::move(w.b);
}

FitResult deserialize(const char* data, std::size_t size, std::size_t& index) {
  ByteReader rd{data, size, "deserialize: fit result"};
  FitResult r;
  index = rd.pod<std::uint64_t>();
  FitSummary& S = r.summary;
  S.status = static_cast<FitStatus>(rd.pod<std::int32_t>());
  S.termination = rd.str();
  S.message = rd.str();
  S.usable = rd.pod<std::uint8_t>() != 0;
  S.iterations = rd.pod<std::int32_t>();
  S.simulations = rd.pod<std::int64_t>();
  S.wall_s = rd.pod<double>(), S.cost = rd.pod<double>(), S.rmse_mmHg = rd.pod<double>(), S.noise_var = rd.pod<double>();
  S.n_residuals = rd.pod<std::int32_t>();
  const auto ns = rd.pod<std::uint64_t>();
  if (ns > rd.left) rd.truncated();
  for (std::uint64_t k = 0; k < ns; ++k) {
    StartRecord& st = r.starts.emplace_back();
    st.start = rd.vec(), st.end = rd.vec(), st.cost = rd.pod<double>();
    st.iterations = rd.pod<std::int32_t>(), st.status = static_cast<FitStatus>(rd.pod<std::int32_t>());
  }
  for (auto* v : {&r.estimate, &r.std_error, &r.ci95_low, &r.ci95_high, &r.covariance, &r.correlation}) *v = rd.vec();
  const auto ni = rd.pod<std::uint64_t>();
  if (ni > rd.left) rd.truncated();
  for (std::uint64_t k = 0; k < ni; ++k) r.identifiable.push_back(rd.pod<std::int32_t>());
  for (auto* pv : {&r.profile_value, &r.profile_chi2}) {
    const auto n = rd.pod<std::uint64_t>();
    if (n > rd.left) rd.truncated();
    for (std::uint64_t k = 0; k < n; ++k) pv->push_back(rd.vec());
  }
  for (auto* v : {&r.data.time_s, &r.data.sbp, &r.data.dbp, &r.sbp_model, &r.dbp_model}) *v = rd.vec();
  if (rd.left != 0) throw std::runtime_error("deserialize: trailing bytes after the fit result");
  return r;
}

}  // namespace cvsid::fitting
