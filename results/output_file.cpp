// Lock, same-file check, ownership rule and temp+rename of results/output_file.hpp.
#include "results/output_file.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "core/error.hpp"

namespace cvsid::results {
namespace fs = std::filesystem;

namespace {

std::string errno_text() { return std::strerror(errno); }

const char* kind_of(mode_t m) {
  if (S_ISDIR(m)) return "a directory";
  if (S_ISFIFO(m)) return "a FIFO";
  if (S_ISCHR(m) || S_ISBLK(m)) return "a device";
  if (S_ISSOCK(m)) return "a socket";
  return "not a regular file";
}

// The file a --out names: a symbolic link is followed so that the link survives the rename.
std::string resolve_target(const std::string& path) {
  std::error_code ec;
  if (!fs::is_symlink(path, ec)) return path;
  if (!fs::exists(path, ec))
    throw InputError(path + ": is a symbolic link to a missing file (point it at a results file or remove it)");
  return fs::canonical(path).string();
}

// fsync of a file or directory; a failure means the data may not be on disk.
void sync_path(const std::string& path, int flags) {
  const int fd = ::open(path.c_str(), flags | O_CLOEXEC);
  if (fd < 0) throw LibraryError(path + ": cannot open to sync (" + errno_text() + ")");
  const int rc = ::fsync(fd);
  const std::string why = rc != 0 ? errno_text() : "";
  ::close(fd);
  if (rc != 0) throw LibraryError(path + ": fsync failed (" + why + ")");
}

}  // namespace

Output::Output(OutputSpec spec) : spec_(std::move(spec)) {
  target_ = resolve_target(spec_.path);
  temp_ = target_ + (spec_.kind == OutputSpec::Kind::Incremental ? ".part" : ".tmp");
  lock_path_ = target_ + ".lock";

  // 1. The lock, before anything else. A releasing run unlinks the lock file; if that happened
  //    between our open() and flock(), we hold a lock on a dead inode: open the path again.
  for (int attempt = 0; lock_fd_ < 0; ++attempt) {
    const int fd = ::open(lock_path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0)
      throw InputError(spec_.path + ": cannot create output file (" + lock_path_ + ": " + errno_text() + ")");
    if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
      const int e = errno;
      ::close(fd);
      if (e == EWOULDBLOCK)
        throw InputError(spec_.path + ": another cvsid run is writing this file (it holds " + lock_path_ +
                         "); wait for it or choose another --out");
      throw InputError(spec_.path + ": cannot lock " + lock_path_ + " (" + std::strerror(e) + ")");
    }
    struct stat held {}, now {};
    if (::fstat(fd, &held) == 0 && ::stat(lock_path_.c_str(), &now) == 0 && held.st_dev == now.st_dev &&
        held.st_ino == now.st_ino) {
      lock_fd_ = fd;
    } else {
      ::close(fd);
      if (attempt > 100) throw InputError(spec_.path + ": cannot lock " + lock_path_ + " (it keeps being replaced)");
    }
  }

  // 2. What is at the target now (and at the in-progress name).
  try {
    for (const std::string* p : {&target_, &temp_}) {
      struct stat st {};
      if (::stat(p->c_str(), &st) != 0) continue;
      if (!S_ISREG(st.st_mode))
        throw InputError(*p + ": is " + std::string(kind_of(st.st_mode)) + ", not a results file; choose another --out");
      for (const std::string& in : spec_.inputs) {
        struct stat is {};
        if (!in.empty() && ::stat(in.c_str(), &is) == 0 && is.st_dev == st.st_dev && is.st_ino == st.st_ino)
          throw InputError(spec_.path + ": is also an input of this run (" + in + "); choose another --out");
      }
    }
    struct stat st {};
    if (!spec_.force && ::stat(target_.c_str(), &st) == 0) {
      std::string why;
      try {
        const File f = File::open(target_, Mode::ReadOnly);
        if (!f.exists(spec_.group)) why = "a cvsid results file without " + spec_.group + " (written by another command)";
      } catch (const InputError& e) {
        why = "not a cvsid results file (" + std::string(e.what()) + ")";
      }
      if (!why.empty())
        throw InputError(spec_.path + ": exists and is " + why + "; use --force to replace it");
    }
  } catch (...) {
    release_lock();
    throw;
  }
}

Output::~Output() {
  if (!committed_ && spec_.kind == OutputSpec::Kind::Whole) ::unlink(temp_.c_str());
  release_lock();
}

void Output::release_lock() noexcept {
  if (lock_fd_ < 0) return;
  ::unlink(lock_path_.c_str());  // while still holding it: see the retry in the constructor
  ::close(lock_fd_);
  lock_fd_ = -1;
}

bool Output::has_part() const {
  std::error_code ec;
  return spec_.kind == OutputSpec::Kind::Incremental && fs::exists(temp_, ec);
}

File Output::create(const RootInfo& info) { return File::create(temp_, info); }

File Output::resume() { return File::open(temp_, Mode::ReadWrite); }

void Output::commit(File& f) {
  if (f.path() != temp_) throw std::logic_error(f.path() + ": not the file of this Output (" + temp_ + ")");
  f.close();
  sync_path(temp_, O_RDONLY);
  if (::rename(temp_.c_str(), target_.c_str()) != 0)
    throw LibraryError(temp_ + ": cannot rename onto " + target_ + " (" + errno_text() + "); " + target_ +
                       " is unchanged");
  committed_ = true;
  const fs::path dir = fs::path(target_).parent_path();
  sync_path(dir.empty() ? "." : dir.string(), O_RDONLY | O_DIRECTORY);  // the rename itself
}

}  // namespace cvsid::results
