// SIGINT/SIGTERM while a command runs: one handler for every command, in one of two ways.
//
// - Stop (cohort fit, cli/cmd_fit.cpp): the handler only sets stop_flag(); the command commits
//   what is finished, says how to resume and exits with 128 + signal itself.
// - Exit (simulate, baroreflex, tune, study, population fit): the handler removes the files
//   given (a whole-file result's temporary <out>.tmp and its <out>.lock; an incremental
//   <out>.part stays, it is what --resume continues from), writes the given line and the
//   signal number to stderr and ends the process with 128 + signal. Only async-signal-safe
//   calls (unlink, write, _exit) run in the handler, so it may interrupt anything, HDF5
//   included: what it leaves is what SIGKILL would leave, minus the files it removes.
//
// One guard at a time (the process runs one command); the destructor restores the previous
// handlers.
#pragma once
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

namespace cvsid::cli {

namespace signal_state {
inline std::atomic<bool> stop{false};
inline volatile std::sig_atomic_t received = 0;
inline bool exit_now = false;
inline std::string message;             // written before the signal number
inline std::string message_tail;        // written after it
inline std::vector<std::string> remove;  // unlinked before exiting
extern "C" inline void on_signal(int sig) {
  received = sig;
  stop.store(true);
  if (!exit_now) return;
  for (const std::string& p : remove) ::unlink(p.c_str());
  char num[8];
  int n = 0;
  for (int s = sig; n == 0 || s > 0; s /= 10) num[n++] = static_cast<char>('0' + s % 10);
  char digits[8];
  for (int k = 0; k < n; ++k) digits[k] = num[n - 1 - k];
  ssize_t ignored = ::write(STDERR_FILENO, message.data(), message.size());
  ignored = ::write(STDERR_FILENO, digits, static_cast<size_t>(n));
  ignored = ::write(STDERR_FILENO, message_tail.data(), message_tail.size());
  (void)ignored;
  ::_exit(128 + sig);
}
}  // namespace signal_state

// Exit mode: `before` + signal number + `after` on stderr, `remove` unlinked.
struct ExitOnSignal {
  std::string before, after;
  std::vector<std::string> remove;
};

class SignalGuard {
 public:
  // Stop mode.
  SignalGuard() { install(); }
  explicit SignalGuard(ExitOnSignal e) {
    signal_state::message = std::move(e.before);
    signal_state::message_tail = std::move(e.after);
    signal_state::remove = std::move(e.remove);
    signal_state::exit_now = true;
    install();
  }
  SignalGuard(const SignalGuard&) = delete;
  SignalGuard& operator=(const SignalGuard&) = delete;
  ~SignalGuard() {
    sigaction(SIGINT, &old_int_, nullptr);
    sigaction(SIGTERM, &old_term_, nullptr);
    signal_state::exit_now = false;
  }
  const std::atomic<bool>* stop_flag() const { return &signal_state::stop; }
  std::atomic<bool>* stop_flag() { return &signal_state::stop; }
  int signal() const { return static_cast<int>(signal_state::received); }

 private:
  void install() {
    struct sigaction sa = {};
    sa.sa_handler = signal_state::on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &old_int_);
    sigaction(SIGTERM, &sa, &old_term_);
  }
  struct sigaction old_int_ = {}, old_term_ = {};
};

// The lock of an output --out (base/output_target.hpp names it "<target>.lock", the target being
// the file a symbolic link points to).
inline std::string lock_path_of(const std::string& out) {
  std::error_code ec;
  const std::string target =
      std::filesystem::is_symlink(out, ec) ? std::filesystem::weakly_canonical(out, ec).string() : out;
  return target + ".lock";
}

// Exit mode for a command writing one whole file (results::Output `temp` renamed onto `target`):
// a signal removes <target>.tmp and <target>.lock; the previous `target` stays as it was.
inline ExitOnSignal discard_on_signal(const std::string& command, const std::string& temp, const std::string& target) {
  return {command + ": interrupted by signal ", "; " + target + " is unchanged, nothing else left behind\n",
          {temp, target + ".lock"}};
}
// Exit mode for a command that commits its work to <out>.part as it goes (study, population fit):
// the lock is removed, the .part stays, and the line says how to continue.
inline ExitOnSignal resume_on_signal(const std::string& command, const std::string& out, const std::string& command_line) {
  std::string again = command_line;
  if (again.find(" --resume") == std::string::npos) again += " --resume";
  return {command + ": interrupted by signal ",
          "; the work committed so far stays in " + out + ".part; continue with:\n  " + again + "\n", {lock_path_of(out)}};
}

}  // namespace cvsid::cli
