// Subcommand registration for the `cvsid` executable. Each subcommand lives in
// cli/cmd_<name>.cpp and defines add_<name>(), which creates its CLI11 subcommand, its options
// and a callback doing the work. Callbacks report bad input by throwing cvsid::InputError
// (main prints "cvsid: error: <msg>" and exits 2). cli/ holds argument parsing and wiring only.
#pragma once
#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "base/limits.hpp"
#include "core/tolerances.hpp"
#include "core/vocabulary.hpp"

namespace cvsid::cli {

struct Common {
  std::string command_line;  // the full command line, stored in every result file
  int threads = 1;           // --threads N (global option)
};

// An option whose value is one of E's names (core/vocabulary.hpp), of `allowed` only when given;
// stored in `var` when present. A name outside them is a CLI error naming the option and the set.
// Var: E, or std::optional<E> for an option whose absence means a default decided later.
template <Named E, class Var>
CLI::Option* add_choice(CLI::App* sub, const std::string& name, Var& var, const std::string& help,
                        std::initializer_list<E> allowed) {
  std::vector<std::string> ok;
  for (const auto& [v, n] : Names<E>::all)
    if (from_string<E>(n, allowed)) ok.emplace_back(n);
  return sub->add_option_function<std::string>(name, [&var](const std::string& s) { var = *from_string<E>(s); }, help)
      ->check(CLI::IsMember(ok));
}
template <Named E>
CLI::Option* add_choice(CLI::App* sub, const std::string& name, E& var, const std::string& help) {
  return add_choice<E>(sub, name, var, help, {});
}

// A CLI11 check from a rule on a number: `violation(v)` is "" when v is fine, else the rule's
// text; the message names the option, the value and the rule ("--sigma: inf: must be ...").
// Text that is not a number fails the same way.
template <class Violation>
CLI::Validator number_rule(Violation violation) {
  return CLI::Validator(
      [violation](std::string& text) -> std::string {
        // strtod, not stod: a denormal such as 1e-320 is a number (stod throws out_of_range).
        char* end = nullptr;
        const double v = std::strtod(text.c_str(), &end);
        if (text.empty() || end != text.c_str() + text.size()) return text + ": must be a number";
        const std::string why = violation(v);
        return why.empty() ? std::string() : text + ": " + why;
      },
      "NUMBER");
}
// Finite: NaN and inf are refused (an option whose absence is its default may not be "nan").
inline std::string finite_violation(double v) { return std::isfinite(v) ? "" : "must be finite"; }

// --max-output GB, the same option and rule (base/limits.hpp) in every command that has it.
inline CLI::Option* add_max_output(CLI::App* sub, double& gb, const std::string& what) {
  return sub->add_option("--max-output", gb, "refuse a " + what + " whose result would exceed this many GB (estimated before it starts; default 4)")
      ->check(number_rule(limits::max_output_violation));
}

void add_simulate(CLI::App& app, Common& common);
void add_baroreflex(CLI::App& app, Common& common);
void add_fit(CLI::App& app, Common& common);
void add_study(CLI::App& app, Common& common);
void add_tune(CLI::App& app, Common& common);
void add_import(CLI::App& app, Common& common);
void add_plot(CLI::App& app, Common& common);
// `simulate --model controller` (cli/cmd_simulate_controller.cpp); duration_s, sample_every_s <= 0: defaults.
void simulate_controller(const std::string& inputs, const std::vector<std::string>& sets, double duration_s, double sample_every_s, const Tolerances& tol, Integrator integrator, const std::string& out, bool force, double max_output_gb, const Common& common);

}  // namespace cvsid::cli
