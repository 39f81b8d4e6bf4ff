// Named parameter sets (docs/model.md "Parameter sets"): a set replaces some of a model's
// defaults by name, e.g. model D's "legacy-exercise" (the exercise response before the
// physiological defaults). "default" is every model's table as it stands. One source for the
// CLI's --parameter-set, the configs' `parameter_set` key and Python's parameter_set=.
#pragma once
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/params.hpp"

namespace cvsid::models {

struct ParamValue {
  const char* name;  // a docs/model.md parameter name of the model
  double value;
};
struct ParamSet {
  const char* name;  // e.g. "legacy-exercise"
  const char* what;  // one line for --help and messages
  std::span<const ParamValue> values;
};

inline constexpr std::string_view kDefaultSet = "default";

// The named sets of model `model_name` ("default" is implicit and not listed).
std::span<const ParamSet> parameter_sets(std::string_view model_name);

// "default,<name>,...": the names a model accepts.
std::string parameter_set_names(std::string_view model_name);

// The defaults of `table` (model `model_name`) with set `set` applied; "" and "default" leave
// them. Throws InputError "<context> <set>: unknown parameter set for model <model> (known: ...)".
std::vector<double> set_defaults(std::span<const ParamInfo> table, std::string_view model_name, std::string_view set,
                                 const std::string& context = "--parameter-set");

}  // namespace cvsid::models
