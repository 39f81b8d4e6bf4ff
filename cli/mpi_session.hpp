// MPI for the lifetime of one `cvsid study` or `cvsid fit` run; inactive (rank 0 of 1) unless
// the process was launched by mpirun/srun (OMPI_COMM_WORLD_SIZE, PMIX_RANK or PMI_RANK in the
// environment), so the binary runs on a machine without an MPI launcher.
#pragma once
#include <cstdlib>
#include <string>

#include "base/error.hpp"

#ifdef CVSID_HAVE_MPI
#include <mpi.h>
#endif

namespace cvsid::cli {

inline bool launched_by_mpi() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK"})
    if (std::getenv(v)) return true;
  return false;
}

class MpiSession {
 public:
  MpiSession() {
    if (!launched_by_mpi()) return;
#ifdef CVSID_HAVE_MPI
    int provided = 0;  // FUNNELED: only the main thread calls MPI (worker threads never do)
    check(MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
    active_ = true;
    check(MPI_Comm_rank(MPI_COMM_WORLD, &rank_), "MPI_Comm_rank");
    check(MPI_Comm_size(MPI_COMM_WORLD, &size_), "MPI_Comm_size");
#else
    const char* n = std::getenv("OMPI_COMM_WORLD_SIZE");
    if (n && std::atoi(n) > 1)
      throw InputError("this cvsid was built without MPI (CVSID_WITH_MPI=OFF): run it without mpirun");
#endif
  }
  ~MpiSession() {
#ifdef CVSID_HAVE_MPI
    if (active_) MPI_Finalize();
#endif
  }
  MpiSession(const MpiSession&) = delete;
  MpiSession& operator=(const MpiSession&) = delete;
  int rank() const { return rank_; }
  int size() const { return size_; }
  void barrier() const {
#ifdef CVSID_HAVE_MPI
    if (active_) check(MPI_Barrier(MPI_COMM_WORLD), "MPI_Barrier");
#endif
  }
  bool active() const { return active_; }
  // A failing rank must not leave the others waiting in a barrier.
  [[noreturn]] void abort(int code) const {
#ifdef CVSID_HAVE_MPI
    if (active_) MPI_Abort(MPI_COMM_WORLD, code);
#endif
    std::exit(code);
  }

 private:
  static void check(int rc, const char* call) {
    if (rc != 0) throw LibraryError(std::string(call) + " failed with code " + std::to_string(rc));
  }
  int rank_ = 0, size_ = 1;
  bool active_ = false;
};

}  // namespace cvsid::cli
