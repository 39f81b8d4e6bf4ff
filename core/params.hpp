// Parameter tables: every model names its parameters exactly as docs/model.md does, with the unit
// docs/model.md states and a validity rule. A model's parameters live in a flat array indexed by the
// model's enum (so one table serves --set, batch CSVs, fitting and sensitivity seeding).
#pragma once
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "base/instance_table.hpp"

namespace cvsid {

enum class Rule { Positive, NonNegative, Any, Fraction };  // Fraction: within [0, 1]

struct ParamInfo {
  const char* name;   // docs/model.md name, e.g. "K_Sao"
  const char* unit;   // unit of the stored value, e.g. "N/m^5"
  double value;       // docs/model.md default
  Rule rule;
  const char* what;   // one-line description
};

// Index of `name` in `table`, or -1.
int find_param(std::span<const ParamInfo> table, std::string_view name);

// Throws InputError "<context>: <name>=<value> <rule text>" when `value` breaks the rule.
void check_param(const ParamInfo& info, double value, const std::string& context);

// Default values of a table.
std::vector<double> default_params(std::span<const ParamInfo> table);

// Applies "NAME=VALUE" assignments to `values` (context names where they came from, e.g.
// "--set"). Unknown names, malformed numbers and rule violations throw InputError naming the
// parameter and listing the model's parameter names for unknown ones.
// Rules between parameters (docs/limits.md), for whichever of them `table` holds: Tsys < T
// (systole is part of the beat), Pd_lv < Ps_lv and Pd_rv < Ps_rv (a source's diastolic pressure
// is below its systolic one). Throws InputError "<context>: <a>=<x> must be < <b>=<y> (<why>)".
void check_relations(std::span<const ParamInfo> table, std::span<const double> values, const std::string& context);

// Parses NAME=VALUE assignments into `values` (each checked by its rule, then the relations).
void apply_assignments(std::span<const ParamInfo> table, const std::vector<std::string>& assigns,
                       std::vector<double>& values, const std::string& model_name,
                       const std::string& context = "--set");

// Comma-separated list of the table's names (for messages and --help).
std::string param_names(std::span<const ParamInfo> table);


// Each instance's full parameter vector: `base` with the row's columns set. Throws InputError
// naming the row (and column) for an unknown column, an empty or duplicate id, a value that
// breaks its rule or the relations (check_param, check_relations).
std::vector<std::vector<double>> instance_params(const InstanceTable& t, std::span<const ParamInfo> table,
                                                 const std::vector<double>& base, std::string_view model_name);

}  // namespace cvsid
