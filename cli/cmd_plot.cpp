// `cvsid plot F.h5 --out DIR`: draws PNG figures of whatever F.h5 holds with scripts/plot.py, which
// runs the Python package's plotting command (python/cvsid/plot.py; Debian's /usr/bin/python3 with
// matplotlib, h5py, pandas; CVSID_PYTHON / CVSID_PLOT_SCRIPT override).
// The script is looked up beside an installed executable first (CVSID_PLOT_FROM_BIN, e.g.
// ../share/cvsid/plot.py), then in the source tree the executable was built from.
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>

#include "cli/commands.hpp"
#include "core/error.hpp"
#include "results/h5file.hpp"

namespace cvsid::cli {

static std::string quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// The installed copy if it exists (works without the source tree), else the source tree's.
static std::string plot_script() {
  if (const char* script = std::getenv("CVSID_PLOT_SCRIPT")) return script;
  std::error_code ec;
  const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const auto installed = (exe.parent_path() / CVSID_PLOT_FROM_BIN).lexically_normal();
    if (std::filesystem::exists(installed, ec)) return installed.string();
  }
  return CVSID_SOURCE_DIR "/scripts/plot.py";
}

void add_plot(CLI::App& app, Common&) {
  auto* sub = app.add_subcommand("plot", "draw PNG figures of a results file (any group it holds)");
  auto file = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  sub->add_option("file", *file, "results file (.h5) written by cvsid")->required();
  sub->add_option("--out", *out, "directory for the PNG files (created if missing)")->required();
  sub->callback([file, out] {
    if (!std::filesystem::exists(*file)) throw InputError(*file + ": no such results file");
    // Refuses a file that is not HDF5, not cvsid's schema or of a schema_version this build does
    // not know, before the script guesses at its layout.
    results::File::open(*file, results::Mode::ReadOnly).close();
    const char* py = std::getenv("CVSID_PYTHON");
    std::string cmd = quote(py ? py : "/usr/bin/python3") + " " +
                      quote(plot_script()) + " " + quote(*file) +
                      " --out " + quote(*out);
    const int rc = std::system(cmd.c_str());
    if (rc == -1) throw LibraryError("cannot start " + std::string(py ? py : "/usr/bin/python3") + " for scripts/plot.py");
    if (WIFSIGNALED(rc))
      throw InputError(*file + ": plotting failed (scripts/plot.py killed by signal " + std::to_string(WTERMSIG(rc)) + ")");
    if (WEXITSTATUS(rc) != 0)
      throw InputError(*file + ": plotting failed (scripts/plot.py exited with code " + std::to_string(WEXITSTATUS(rc)) + ")");
  });
}

}  // namespace cvsid::cli
