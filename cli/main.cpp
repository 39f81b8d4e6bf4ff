// The `cvsid` executable: parses arguments, wires subcommands (cli/cmd_*.cpp) and maps errors
// to exit codes: 0 success, 2 bad input (one line "cvsid: error: ..."), 3 library/internal.
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "cli/commands.hpp"
#include "base/error.hpp"

// CVSID_PARSE_ONLY=1: parse and check the command line (options, types, ranges, requirements,
// exclusions) but run no subcommand: the main app's parse-complete callback runs after every
// check and before any subcommand callback, and stops there. tests/check_docs.py checks every
// command the docs cite so.
struct ParseOnlyDone {};

int main(int argc, char** argv) {
  using namespace cvsid;
  // A file size limit (ulimit -f) must be a write error (EFBIG, exit 3 naming the file), not a
  // signal that kills the run halfway through a write.
  std::signal(SIGXFSZ, SIG_IGN);
  cli::Common common;
  for (int i = 0; i < argc; ++i) common.command_line += (i ? " " : "") + std::string(argv[i]);
  CLI::App app{"cvsid " CVSID_VERSION
               " — cardiovascular + baroreflex simulation, identification and parameter studies.\n"
               "Models (docs/model.md): open-loop (A), baroreflex (B), controller (C), closed-loop (D).\n"
               "Every result is an HDF5 file (schema: docs/schema.md); `cvsid plot` draws it."};
  app.require_subcommand(1);
  app.set_version_flag("--version", CVSID_VERSION);
  app.add_option("--threads", common.threads, "worker threads for batches, cohorts and studies (default 1)")
      ->check(CLI::Range(1, 1024));
  cli::add_simulate(app, common);
  cli::add_plot(app, common);
  cli::add_import(app, common);
  cli::add_tune(app, common);
  cli::add_baroreflex(app, common);
  cli::add_fit(app, common);
  cli::add_study(app, common);
  if (std::getenv("CVSID_PARSE_ONLY")) app.parse_complete_callback([] { throw ParseOnlyDone{}; });
  try {
    app.parse(argc, argv);
  } catch (const ParseOnlyDone&) {
    return 0;
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    // Bad command line: one line naming the option and the rule, exit 2 like any bad input.
    // A word where the subcommand belongs that is none of them (CLI11 leaves it in remaining()
    // and would only say "A subcommand is required"): name it and the known ones.
    const std::vector<std::string> rest = app.remaining();
    if (app.get_subcommands().empty() && !rest.empty() && !rest.front().empty() && rest.front().front() != '-') {
      std::string known;
      for (const CLI::App* s : app.get_subcommands([](CLI::App*) { return true; }))
        known += (known.empty() ? "" : ", ") + s->get_name();
      std::fprintf(stderr, "cvsid: error: %s: not a subcommand (known: %s; see cvsid --help)\n", rest.front().c_str(),
                   known.c_str());
      return 2;
    }
    std::fprintf(stderr, "cvsid: error: %s (see cvsid --help)\n", e.what());
    return 2;
  } catch (const InputError& e) {
    std::fprintf(stderr, "cvsid: error: %s\n", e.what());
    return 2;
  } catch (const LibraryError& e) {
    std::fprintf(stderr, "cvsid: library error: %s\n", e.what());
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "cvsid: internal error: %s\n", e.what());
    return 3;
  }
  return 0;
}
