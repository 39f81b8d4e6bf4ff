// The cohort runner: fits the patients of a cohort on worker threads (and, through a
// WorkSource, on other MPI ranks), handing patients out on demand and committing each result
// as soon as it is finished.
//
// Work distribution: patients differ up to 100x in cost, so nothing is assigned up front. The
// calling thread asks its WorkSource for one patient index whenever a worker is free and hands
// it to that worker; a finished result goes back to the calling thread, which delivers it
// (commit callback, or a message to the MPI lead: fitting/cohort_mpi.hpp). Results do not depend
// on which thread or rank fitted a patient: fit_patient seeds the multistart by the patient's
// index and shares no state.
//
// Threads: only the calling thread calls the WorkSource (so MPI needs only FUNNELED and the
// HDF5 writer behind the commit callback is used from one thread). Workers only run fit_one.
// Once the source has no patient left, the workers without one are lent (SpareThreads) to the
// patients still in flight, whose starts then run in parallel (fitting/fit.hpp): a cohort's tail,
// or a cohort smaller than the thread count, keeps every thread busy, never more than `threads`.
//
// Interruption: when *stop becomes true (a signal handler), no further patient is handed out
// and run_cohort returns at once with interrupted = true, without waiting for the patients in
// flight (each may take minutes). Their worker threads are detached and keep running on the
// runner's own state; the caller must then end the process (std::_Exit) without returning
// into anything fit_one refers to. Every result delivered before remains committed.
#pragma once
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fitting/fit.hpp"

namespace cvsid::fitting {

// What fitting patient i needs: make(i) builds its problem (may throw: that patient gets a
// status-2 result with the message), p0(i) its start, sigma(i) its noise sd (NaN unknown).
struct CohortJob {
  std::function<std::unique_ptr<Problem>(std::size_t)> make;
  std::function<std::vector<double>(std::size_t)> p0;
  std::function<double(std::size_t)> sigma;
  std::size_t n = 0;
};

// Fits patient i of job; never throws: any exception (a missing or malformed data file, a
// failing library) becomes a status-2 result whose message is the exception's text, with every
// vector sized like a fitted result's (NaN / 0) so writers need no special case.
// spare: the threads its starts may borrow (run_cohort's).
FitResult fit_one(const CohortJob& job, const FitOptions& opt, std::size_t i, SpareThreads* spare = nullptr);
// The status-2 result fit_one gives for a patient that could not be fitted.
FitResult failed_result(const FitOptions& opt, const std::string& message, double wall_s);

// Hands out patient indices and takes finished results; called from run_cohort's calling
// thread only.
class WorkSource {
 public:
  virtual ~WorkSource() = default;
  virtual std::optional<std::size_t> next() = 0;           // nullopt: no more work for this process
  virtual void deliver(std::size_t i, FitResult&& r) = 0;  // a finished patient
  // Lets a lead process serve the others (answer requests, commit their results); true while
  // other processes may still deliver results. Called often (every few ms).
  virtual bool serve() { return false; }
  // This process has delivered everything (not called when interrupted).
  virtual void finish() {}
};

// The patients `pending` (in this order) of this process, each delivered to commit(i, result).
class LocalSource final : public WorkSource {
 public:
  LocalSource(std::vector<std::size_t> pending, std::function<void(std::size_t, FitResult&&)> commit)
      : pending_(std::move(pending)), commit_(std::move(commit)) {}
  std::optional<std::size_t> next() override {
    if (k_ >= pending_.size()) return std::nullopt;
    return pending_[k_++];
  }
  void deliver(std::size_t i, FitResult&& r) override { commit_(i, std::move(r)); }

 private:
  std::vector<std::size_t> pending_;
  std::size_t k_ = 0;
  std::function<void(std::size_t, FitResult&&)> commit_;
};

struct CohortOutcome {
  std::size_t fitted = 0;    // results this process computed and delivered
  bool interrupted = false;  // *stop was seen (see the header comment)
};

// Runs fit(i, spare) for every index src hands out, on `threads` (>= 1) worker threads; spare
// holds the workers left idle once src has no more patients (see the header comment).
CohortOutcome run_cohort(WorkSource& src, int threads, std::function<FitResult(std::size_t, SpareThreads&)> fit,
                         const std::atomic<bool>* stop = nullptr);
// The same for a fit that does not borrow threads.
CohortOutcome run_cohort(WorkSource& src, int threads, std::function<FitResult(std::size_t)> fit,
                         const std::atomic<bool>* stop = nullptr);

// Progress of a cohort in one line per report, rate-limited: "<what>: D/N patients done (x%),
// elapsed E, ETA T". `already` patients were done before this run (resume) and do not count
// for the rate.
class Progress {
 public:
  Progress(std::string what, std::size_t total, std::size_t already, double min_interval_s = 1.0);
  void done_one();   // prints when min_interval_s passed since the last line, and at the last patient
  std::size_t done() const { return done_; }

 private:
  std::string what_;
  std::size_t total_, already_, done_;
  double min_interval_s_, start_s_, last_s_;
};

// A result as bytes and back (for MPI messages): the exact doubles and strings, so a patient
// fitted on another rank is committed bit-identical to one fitted by the lead.
std::vector<char> serialize(std::size_t index, const FitResult& r);
FitResult deserialize(const char* data, std::size_t size, std::size_t& index);  // throws std::runtime_error if malformed

}  // namespace cvsid::fitting
