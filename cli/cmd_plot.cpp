// `cvsid plot F.h5 --out DIR [--window T0:T1] [--page S] [--max-pages N]`: draws PNG figures of
// whatever F.h5 holds with scripts/plot.py, which
// runs the Python package's plotting command (python/cvsid/plot_command.py; Debian's /usr/bin/python3 with
// matplotlib, h5py, pandas; CVSID_PYTHON / CVSID_PLOT_SCRIPT override).
// The script is looked up beside an installed executable first (CVSID_PLOT_FROM_BIN, e.g.
// ../share/cvsid/plot.py), then in the source tree the executable was built from.
// --window, --page and --max-pages choose what of a recording (/record) is drawn; parsed here, so
// a bad value is the executable's one-line error before Python starts.
#include <sys/wait.h>

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <optional>

#include "cli/commands.hpp"
#include "base/error.hpp"
#include "base/format.hpp"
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

// "T0:T1" -> (T0, T1) with 0 <= T0 < T1 (s), else InputError naming the option and the rule.
static std::pair<double, double> parse_window(const std::string& s) {
  const auto colon = s.find(':');
  double t[2] = {NAN, NAN};
  bool ok = colon != std::string::npos;
  for (int k = 0; ok && k < 2; ++k) {
    const char* b = s.data() + (k == 0 ? 0 : colon + 1);
    const char* e = k == 0 ? s.data() + colon : s.data() + s.size();
    const auto r = std::from_chars(b, e, t[k]);
    ok = r.ec == std::errc() && r.ptr == e && std::isfinite(t[k]);
  }
  if (!ok || !(t[0] >= 0 && t[0] < t[1])) {
    throw InputError("plot: --window '" + s + "' must be T0:T1 in seconds with 0 <= T0 < T1");
  }
  return {t[0], t[1]};
}

void add_plot(CLI::App& app, Common&) {
  auto* sub = app.add_subcommand("plot", "draw PNG figures of a results file (any group it holds)");
  auto file = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  sub->add_option("file", *file, "results file (.h5) written by cvsid")->required();
  sub->add_option("--out", *out, "directory for the PNG files (created if missing)")->required();
  // Given values only are passed on: the defaults are the plotting command's (python/cvsid/plot_command.py).
  struct RecordView {
    std::string window;
    std::optional<double> page_s;
    std::optional<int> max_pages;
  };
  auto view = std::make_shared<RecordView>();
  sub->add_option("--window", view->window, "a recording (import wfdb --signals): draw only T0:T1 (s), e.g. 120:180");
  sub->add_option("--page", view->page_s, "a recording: seconds per page (default 60)");
  sub->add_option("--max-pages", view->max_pages, "a recording: at most this many pages (default 20)");
  sub->callback([file, out, view] {
    std::string record_args;
    if (!view->window.empty()) {
      const auto [t0, t1] = parse_window(view->window);
      record_args += " --window " + quote(shortest(t0) + ":" + shortest(t1));
    }
    if (view->page_s) {
      if (!(std::isfinite(*view->page_s) && *view->page_s > 0)) {
        throw InputError("plot: --page " + shortest(*view->page_s) + " must be > 0 s");
      }
      record_args += " --page " + shortest(*view->page_s);
    }
    if (view->max_pages) {
      if (*view->max_pages < 1) throw InputError("plot: --max-pages " + std::to_string(*view->max_pages) + " must be >= 1");
      record_args += " --max-pages " + std::to_string(*view->max_pages);
    }
    if (!std::filesystem::exists(*file)) throw InputError(*file + ": no such results file");
    // Refuses a file that is not HDF5, not cvsid's schema or of a schema_version this build does
    // not know, before the script guesses at its layout.
    results::File::open(*file, results::Mode::ReadOnly).close();
    const char* py = std::getenv("CVSID_PYTHON");
    std::string cmd = quote(py ? py : "/usr/bin/python3") + " " +
                      quote(plot_script()) + " " + quote(*file) +
                      " --out " + quote(*out) + record_args;
    const int rc = std::system(cmd.c_str());
    if (rc == -1) throw LibraryError("cannot start " + std::string(py ? py : "/usr/bin/python3") + " for scripts/plot.py");
    if (WIFSIGNALED(rc))
      throw InputError(*file + ": plotting failed (scripts/plot.py killed by signal " + std::to_string(WTERMSIG(rc)) + ")");
    if (WEXITSTATUS(rc) != 0)
      throw InputError(*file + ": plotting failed (scripts/plot.py exited with code " + std::to_string(WEXITSTATUS(rc)) + ")");
  });
}

}  // namespace cvsid::cli
