// Error types shared by every cvsid target.
//
// InputError: the user's input (a file, a CLI option, a config key) breaks a rule. Its message is
// one line that names the file / line / field and the rule, e.g.
//   "data/bp.csv:12: sbp_mmHg=-4 is outside 0-300 mmHg".
// The CLI prints it as "cvsid: error: <message>" and exits with status 2.
// Recoverable numerical failures are NOT exceptions: they are per-instance statuses (see
// core/status.hpp) so a batch never loses the other instances.
#pragma once
#include <stdexcept>
#include <string>

namespace cvsid {

struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// A library call (SUNDIALS, HDF5, NLopt, ...) returned an error code. Message names call and code.
struct LibraryError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace cvsid
