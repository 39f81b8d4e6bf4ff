// cvsid::OutputTarget — the rules by which every command replaces an output file without ever
// losing results: results::Output (HDF5 results, results/output_file.hpp) and the CSV files of
// `cvsid import` (data/output_files.hpp) both apply them through this one class.
//
// Checked by the constructor, before anything on disk is touched:
// - An exclusive lock (flock on "<out>.lock", beside the target) is held for the object's
//   lifetime; a second run writing the same target is refused at once (InputError), and the
//   file the first run is writing is left alone. (OutputRules::lock = false: the caller's lock
//   covers the target.)
// - A symbolic link is followed: the file it points to is the target (the link stays).
// - The target may not be one of the run's input files (same device and inode), nor a
//   directory or other non-regular file.
// - An existing target is replaced only if `not_ours(target)` returns "" (e.g. a results file
//   holding the command's group, a CSV of the same kind); otherwise it needs force (--force).
// Writing goes to temp(), a name in the target's directory (so the rename stays on one file
// system); commit() fsyncs it and renames it onto the target. Until commit the previous target
// is untouched; an object destroyed without commit removes its temporary file, except for
// Kind::Incremental, whose fixed name "<out>.part" is the state `--resume` continues from.
// Header-only (data/ uses it without linking core). Not thread-safe.
#pragma once
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "base/error.hpp"

namespace cvsid {

struct OutputRules {
  std::string path;                 // the output as given (--out)
  std::vector<std::string> inputs;  // every file the run reads (missing ones are ignored)
  bool force = false;               // --force: replace a file that is not ours
  // "" when an existing target may be replaced, else why not ("not a cvsid results file (...)").
  std::function<std::string(const std::string& target)> not_ours;
  enum class Kind { Whole, Incremental } kind = Kind::Whole;
  // false: the caller holds a lock that covers this target (one for a directory of files written
  // together, data/output_files.hpp), so no "<out>.lock" of its own.
  bool lock = true;
};

class OutputTarget {
 public:
  explicit OutputTarget(OutputRules rules) : rules_(std::move(rules)) {
    // An empty name would become "<dir>/.tmp" and fail only at the rename, after the whole run.
    if (rules_.path.empty()) throw InputError("--out \"\": must name a file");
    target_ = resolve_target(rules_.path);
    temp_ = target_ + (rules_.kind == OutputRules::Kind::Incremental ? ".part" : ".tmp");
    lock_path_ = target_ + ".lock";
    if (rules_.lock) lock();
    try {
      check();
    } catch (...) {
      release_lock();
      throw;
    }
  }
  OutputTarget(const OutputTarget&) = delete;
  OutputTarget& operator=(const OutputTarget&) = delete;
  ~OutputTarget() {
    if (!committed_ && rules_.kind == OutputRules::Kind::Whole) ::unlink(temp_.c_str());
    release_lock();
  }

  const std::string& target() const { return target_; }  // the resolved output
  const std::string& temp() const { return temp_; }      // where the run writes
  bool has_part() const {
    std::error_code ec;
    return rules_.kind == OutputRules::Kind::Incremental && std::filesystem::exists(temp_, ec);
  }
  // fsyncs temp() and renames it onto target(), then fsyncs the directory. Throws LibraryError
  // naming the file if any step fails; the target is then unchanged.
  void commit() {
    sync_path(temp_, O_RDONLY);
    if (::rename(temp_.c_str(), target_.c_str()) != 0)
      throw LibraryError(temp_ + ": cannot rename onto " + target_ + " (" + errno_text() + "); " + target_ +
                         " is unchanged");
    committed_ = true;
    const std::filesystem::path dir = std::filesystem::path(target_).parent_path();
    sync_path(dir.empty() ? "." : dir.string(), O_RDONLY | O_DIRECTORY);  // the rename itself
  }

 private:
  static std::string errno_text() { return std::strerror(errno); }
  static const char* kind_of(mode_t m) {
    if (S_ISDIR(m)) return "a directory";
    if (S_ISFIFO(m)) return "a FIFO";
    if (S_ISCHR(m) || S_ISBLK(m)) return "a device";
    if (S_ISSOCK(m)) return "a socket";
    return "not a regular file";
  }
  // The file an output names: a symbolic link is followed so that the link survives the rename.
  static std::string resolve_target(const std::string& path) {
    std::error_code ec;
    if (!std::filesystem::is_symlink(path, ec)) return path;
    if (!std::filesystem::exists(path, ec))
      throw InputError(path + ": is a symbolic link to a missing file (point it at a results file or remove it)");
    return std::filesystem::canonical(path).string();
  }
  // fsync of a file or directory; a failure means the data may not be on disk.
  static void sync_path(const std::string& path, int flags) {
    const int fd = ::open(path.c_str(), flags | O_CLOEXEC);
    if (fd < 0) throw LibraryError(path + ": cannot open to sync (" + errno_text() + ")");
    const int rc = ::fsync(fd);
    const std::string why = rc != 0 ? errno_text() : "";
    ::close(fd);
    if (rc != 0) throw LibraryError(path + ": fsync failed (" + why + ")");
  }

  // The lock, before anything else. A releasing run unlinks the lock file; if that happened
  // between our open() and flock(), we hold a lock on a dead inode: open the path again.
  void lock() {
    for (int attempt = 0; lock_fd_ < 0; ++attempt) {
      const int fd = ::open(lock_path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
      if (fd < 0)
        throw InputError(rules_.path + ": cannot create output file (" + lock_path_ + ": " + errno_text() + ")");
      if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
        const int e = errno;
        ::close(fd);
        if (e == EWOULDBLOCK)
          throw InputError(rules_.path + ": another cvsid run is writing this file (it holds " + lock_path_ +
                           "); wait for it or choose another --out");
        throw InputError(rules_.path + ": cannot lock " + lock_path_ + " (" + std::strerror(e) + ")");
      }
      struct stat held {}, now {};
      if (::fstat(fd, &held) == 0 && ::stat(lock_path_.c_str(), &now) == 0 && held.st_dev == now.st_dev &&
          held.st_ino == now.st_ino) {
        lock_fd_ = fd;
      } else {
        ::close(fd);
        if (attempt > 100) throw InputError(rules_.path + ": cannot lock " + lock_path_ + " (it keeps being replaced)");
      }
    }
  }

  // What is at the target now (and at the in-progress name).
  void check() const {
    for (const std::string* p : {&target_, &temp_}) {
      struct stat st {};
      if (::stat(p->c_str(), &st) != 0) continue;
      if (!S_ISREG(st.st_mode))
        throw InputError(*p + ": is " + std::string(kind_of(st.st_mode)) + ", not a results file; choose another --out");
      for (const std::string& in : rules_.inputs) {
        struct stat is {};
        if (!in.empty() && ::stat(in.c_str(), &is) == 0 && is.st_dev == st.st_dev && is.st_ino == st.st_ino)
          throw InputError(rules_.path + ": is also an input of this run (" + in + "); choose another --out");
      }
    }
    struct stat st {};
    if (!rules_.force && rules_.not_ours && ::stat(target_.c_str(), &st) == 0) {
      const std::string why = rules_.not_ours(target_);
      if (!why.empty()) throw InputError(rules_.path + ": exists and is " + why + "; use --force to replace it");
    }
  }

  void release_lock() noexcept {
    if (lock_fd_ < 0) return;
    ::unlink(lock_path_.c_str());  // while still holding it: see the retry in lock()
    ::close(lock_fd_);
    lock_fd_ = -1;
  }

  OutputRules rules_;
  std::string target_, temp_, lock_path_;
  int lock_fd_ = -1;
  bool committed_ = false;
};

}  // namespace cvsid
