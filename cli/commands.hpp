// Subcommand registration for the `cvsid` executable. Each subcommand lives in
// cli/cmd_<name>.cpp and defines add_<name>(), which creates its CLI11 subcommand, its options
// and a callback doing the work. Callbacks report bad input by throwing cvsid::InputError
// (main prints "cvsid: error: <msg>" and exits 2). cli/ holds argument parsing and wiring only.
#pragma once
#include <CLI/CLI.hpp>
#include <string>

namespace cvsid::cli {

struct Common {
  std::string command_line;  // the full command line, stored in every result file
  int threads = 1;           // --threads N (global option)
};

void add_simulate(CLI::App& app, Common& common);
void add_baroreflex(CLI::App& app, Common& common);
void add_fit(CLI::App& app, Common& common);
void add_study(CLI::App& app, Common& common);
void add_tune(CLI::App& app, Common& common);
void add_import(CLI::App& app, Common& common);
void add_plot(CLI::App& app, Common& common);
// `simulate --model controller` (cli/cmd_simulate_controller.cpp); duration_s, sample_every_s <= 0: defaults.
void simulate_controller(const std::string& inputs, const std::vector<std::string>& sets, double duration_s, double sample_every_s, double rtol, double atol, const std::string& integrator, const std::string& out, bool force, double max_output_gb, const Common& common);

}  // namespace cvsid::cli
