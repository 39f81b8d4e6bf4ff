#include "fitting/cohort_mpi.hpp"

#include <mpi.h>

#include <cstdint>
#include <string>

#include "fitting/bytes.hpp"

#include "base/error.hpp"

namespace cvsid::fitting {

namespace {
// Message tags: worker -> lead requests, results and "done"; lead -> worker patient indices.
enum Tag : int { kRequest = 101, kIndex = 102, kResult = 103, kDone = 104 };

void check(int rc, const char* call) {
  if (rc != MPI_SUCCESS) throw LibraryError(std::string(call) + " failed with code " + std::to_string(rc));
}

class Lead final : public WorkSource {
 public:
  Lead(std::vector<std::size_t> pending, std::function<void(std::size_t, FitResult&&)> commit, int ranks)
      : pending_(std::move(pending)), commit_(std::move(commit)), waiting_(ranks - 1) {}
  std::optional<std::size_t> next() override {
    if (k_ >= pending_.size()) return std::nullopt;
    return pending_[k_++];
  }
  void deliver(std::size_t i, FitResult&& r) override { commit_(i, std::move(r)); }
  bool serve() override {
    for (;;) {
      int flag = 0;
      MPI_Status st;
      check(MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &flag, &st), "MPI_Iprobe");
      if (!flag) break;
      if (st.MPI_TAG == kResult) {
        int count = 0;
        check(MPI_Get_count(&st, MPI_BYTE, &count), "MPI_Get_count");
        std::vector<char> buf(static_cast<std::size_t>(count));
        check(MPI_Recv(buf.data(), count, MPI_BYTE, st.MPI_SOURCE, kResult, MPI_COMM_WORLD, MPI_STATUS_IGNORE), "MPI_Recv");
        std::size_t i = 0;
        FitResult r = deserialize(buf.data(), buf.size(), i);
        commit_(i, std::move(r));
        continue;
      }
      check(MPI_Recv(nullptr, 0, MPI_BYTE, st.MPI_SOURCE, st.MPI_TAG, MPI_COMM_WORLD, MPI_STATUS_IGNORE), "MPI_Recv");
      if (st.MPI_TAG == kDone) {
        --waiting_;
      } else if (st.MPI_TAG == kRequest) {
        const std::optional<std::size_t> i = next();
        const std::int64_t v = i ? static_cast<std::int64_t>(*i) : -1;
        check(MPI_Send(&v, 1, MPI_INT64_T, st.MPI_SOURCE, kIndex, MPI_COMM_WORLD), "MPI_Send");
      }
    }
    return waiting_ > 0;
  }

 private:
  std::vector<std::size_t> pending_;
  std::size_t k_ = 0;
  std::function<void(std::size_t, FitResult&&)> commit_;
  int waiting_;  // other ranks not done yet
};

class Worker final : public WorkSource {
 public:
  std::optional<std::size_t> next() override {
    check(MPI_Send(nullptr, 0, MPI_BYTE, 0, kRequest, MPI_COMM_WORLD), "MPI_Send");
    std::int64_t v = -1;
    check(MPI_Recv(&v, 1, MPI_INT64_T, 0, kIndex, MPI_COMM_WORLD, MPI_STATUS_IGNORE), "MPI_Recv");
    if (v < 0) return std::nullopt;
    return static_cast<std::size_t>(v);
  }
  void deliver(std::size_t i, FitResult&& r) override {
    const std::vector<char> b = serialize(i, r);
    check(MPI_Send(b.data(), static_cast<int>(b.size()), MPI_BYTE, 0, kResult, MPI_COMM_WORLD), "MPI_Send");
  }
  void finish() override { check(MPI_Send(nullptr, 0, MPI_BYTE, 0, kDone, MPI_COMM_WORLD), "MPI_Send"); }
};
}  // namespace

std::unique_ptr<WorkSource> make_mpi_lead(std::vector<std::size_t> pending,
                                          std::function<void(std::size_t, FitResult&&)> commit, int ranks) {
  return std::make_unique<Lead>(std::move(pending), std::move(commit), ranks);
}

std::unique_ptr<WorkSource> make_mpi_worker() { return std::make_unique<Worker>(); }

void broadcast_from_lead(std::vector<double>& v) {
  check(MPI_Bcast(v.data(), static_cast<int>(v.size()), MPI_DOUBLE, 0, MPI_COMM_WORLD), "MPI_Bcast");
}

namespace {
// Every rank's records to every rank: each rank's (index, record) pairs in one buffer, the
// buffers' sizes by MPI_Allgather, the buffers by MPI_Allgatherv. Collective: every rank calls
// share() at the same point of the fit (after each pass (a), whose patients work() handed out
// on demand).
class PopulationMpi final : public PopulationComm {
 public:
  PopulationMpi() {
    check(MPI_Comm_rank(MPI_COMM_WORLD, &rank_), "MPI_Comm_rank");
    check(MPI_Comm_size(MPI_COMM_WORLD, &size_), "MPI_Comm_size");
  }
  int rank() const override { return rank_; }
  int size() const override { return size_; }
  void share(std::vector<std::vector<char>>& records) override {
    ByteWriter w;
    for (std::size_t i = 0; i < records.size(); ++i) {
      if (records[i].empty()) continue;
      w.pod<std::uint64_t>(i);
      w.pod<std::uint64_t>(records[i].size());
      w.b.insert(w.b.end(), records[i].begin(), records[i].end());
    }
    if (w.b.size() > static_cast<std::size_t>(INT32_MAX)) throw LibraryError("population: a rank's records exceed 2 GB");
    const int mine = static_cast<int>(w.b.size());
    std::vector<int> counts(static_cast<std::size_t>(size_)), displs(counts.size(), 0);
    check(MPI_Allgather(&mine, 1, MPI_INT, counts.data(), 1, MPI_INT, MPI_COMM_WORLD), "MPI_Allgather");
    long long total = 0;
    for (std::size_t r = 0; r < counts.size(); ++r) displs[r] = static_cast<int>(total), total += counts[r];
    if (total > INT32_MAX) throw LibraryError("population: the patients' records exceed 2 GB");
    std::vector<char> all(static_cast<std::size_t>(total));
    check(MPI_Allgatherv(w.b.data(), mine, MPI_BYTE, all.data(), counts.data(), displs.data(), MPI_BYTE, MPI_COMM_WORLD),
          "MPI_Allgatherv");
    ByteReader rd{all.data(), all.size(), "population: records from the other ranks"};
    while (rd.left > 0) {
      const auto i = rd.pod<std::uint64_t>();
      const auto n = rd.pod<std::uint64_t>();
      rd.need(n);
      if (i >= records.size()) throw std::runtime_error("population: record of an unknown patient " + std::to_string(i));
      records[i].assign(rd.p, rd.p + n);
      rd.p += n, rd.left -= n;
    }
  }
  // The cohort runner's sources: rank 0 hands the pass's patients out as its own and the other
  // ranks' threads ask (the results it receives carry nothing: the states follow in share()).
  std::unique_ptr<WorkSource> work(std::vector<std::size_t> pending) override {
    if (rank_ == 0) return make_mpi_lead(std::move(pending), [](std::size_t, FitResult&&) {}, size_);
    return make_mpi_worker();
  }
  void broadcast(std::vector<char>& bytes) override {
    std::uint64_t n = bytes.size();
    check(MPI_Bcast(&n, 1, MPI_UINT64_T, 0, MPI_COMM_WORLD), "MPI_Bcast");
    if (n > static_cast<std::uint64_t>(INT32_MAX)) throw LibraryError("population: a broadcast exceeds 2 GB");
    bytes.resize(n);
    if (n > 0) check(MPI_Bcast(bytes.data(), static_cast<int>(n), MPI_BYTE, 0, MPI_COMM_WORLD), "MPI_Bcast");
  }

 private:
  int rank_ = 0, size_ = 1;
};
}  // namespace

std::unique_ptr<PopulationComm> make_mpi_population_comm() { return std::make_unique<PopulationMpi>(); }

}  // namespace cvsid::fitting
