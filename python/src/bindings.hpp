// Shared pieces of the Python module cvsid._cvsid (python/src/*.cpp): argument conversion at the
// Python edge, numpy results, and the interruption rule.
//
// Interruption: a long call releases the GIL and runs with its own SIGINT handler (Interrupt),
// which only sets a flag. A single simulation passes the flag as its cancellation hook
// (SimulationSpec::cancel, core/observer.hpp CancelCheck) and ends within a step; a batch's
// integrations poll it through StopObserver and stop; cohort fits
// hand out no further patient (the patients in flight finish); studies stop after the current
// batch of samples. The call then raises KeyboardInterrupt. The previous handler (Python's) is
// restored when the call returns.
#pragma once
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <atomic>
#include <csignal>
#include <string>
#include <vector>

#include "core/observer.hpp"
#include "core/params.hpp"

namespace cvsid::py {

namespace pb = pybind11;

// The shortest text that reads back as exactly v.
std::string shortest(double v);

// {name: value} as "NAME=VALUE" assignments (exact round trip), in the dict's order.
std::vector<std::string> assignments(const pb::dict& params);

// A table's values as a dict of columns (names, units, defaults, rules, descriptions).
pb::dict param_table(std::span<const ParamInfo> table);

// A copy of v as a numpy array of the given shape (row-major).
pb::array_t<double> array(const std::vector<double>& v, std::vector<pb::ssize_t> shape);
pb::array_t<double> array(const std::vector<double>& v);

// The flag the SIGINT handler sets during a call (see the header comment).
class Interrupt {
 public:
  Interrupt();   // installs the handler and clears the flag (the first of overlapping calls)
  ~Interrupt();  // restores Python's handler (the last of overlapping calls)
  Interrupt(const Interrupt&) = delete;
  Interrupt& operator=(const Interrupt&) = delete;
  static bool requested() { return flag().load(std::memory_order_relaxed); }
  static std::atomic<bool>& flag();
  // With the GIL held: raises KeyboardInterrupt (throws error_already_set) if SIGINT came.
  void raise_if_requested(const std::string& what) const;
};

// Stops an integration once Interrupt::requested().
class StopObserver final : public Observer {
 public:
  bool on_step(double, double, double, const DenseView&) override { return !Interrupt::requested(); }
};

// The functions of each source file, registered on the module.
void add_simulate(pb::module_& m);
void add_fit(pb::module_& m);
void add_population(pb::module_& m);  // python/src/population.cpp: fit_population
void add_study(pb::module_& m);
void add_wfdb(pb::module_& m);  // python/src/wfdb.cpp: read_wfdb

}  // namespace cvsid::py
