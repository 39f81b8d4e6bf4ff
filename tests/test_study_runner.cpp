// The study runner (studies/study_runner.hpp) through its library interface: resume continues
// from the rows already committed (and keeps them as they are on disk), a finished file only gets
// its analysis again, two ranks give the single-process file bit for bit, and a study whose every
// sample fails still writes its statuses and throws. Small model-A studies (2 s each), and a
// model-D study on the lanes kernel whose numbers do not depend on the rank count or batch size.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "base/error.hpp"
#include "results/h5file.hpp"
#include "results/study_io.hpp"
#include "studies/design.hpp"
#include "studies/study.hpp"
#include "studies/study_runner.hpp"
#include "studies/study_table.hpp"
#include "test_study_common.hpp"

namespace {

using namespace study_test;
namespace st = cvsid::studies;
using cvsid::RowStatus;
using cvsid::results::File;
using cvsid::results::Mode;

constexpr const char* kStudy = R"(model = "open-loop"
[protocol]
duration_s = 2
[parameters]
K_Sao = [4e8, 5e8]
R_Sar = [1e8, 1.5e8]
[design]
type = "lhs"
N = 6
[[outputs]]
kind = "max"
observable = "p_ao"
[[outputs]]
kind = "mean"
observable = "p_ao"
)";

st::StudyRun run_of(const fs::path& cfg, const std::string& out, std::vector<std::string>* lines = nullptr) {
  st::StudyRun r;
  r.config = cfg.string();
  r.out = out;
  r.engine_version = "test";
  r.command_line = "test_study_runner";
  r.batch = 2;
  if (lines) r.progress = [lines](const std::string& l) { lines->push_back(l); };
  return r;
}

std::vector<double> outputs_of(const std::string& path) {
  return File::open(path, Mode::ReadOnly).read_doubles("/study/outputs").data;
}

// Rank `r` of `n` processes run one after the other in this process: the ranks meet only in
// barrier(), and running rank 0 last satisfies every barrier's ordering (rank files written
// before the merge).
class SequentialRank final : public st::Ranks {
 public:
  SequentialRank(int r, int n) : r_(r), n_(n) {}
  int rank() const override { return r_; }
  int size() const override { return n_; }
  void barrier() const override {}

 private:
  int r_, n_;
};

TEST(StudyRunner, ResumeContinuesFromTheCommittedRowsAndKeepsThem) {
  const fs::path cfg = write("runner_resume.toml", kStudy);
  const std::string ref = (out_dir() / "runner_ref.h5").string(), out = (out_dir() / "runner_resume.h5").string();
  fs::remove(ref), fs::remove(out), fs::remove(out + ".part");
  const st::StudySummary s0 = st::run_study(run_of(cfg, ref));
  EXPECT_EQ(s0.samples, 6u);
  EXPECT_EQ(s0.computed, 6u);
  EXPECT_EQ(s0.failed, 0u);

  // An interrupted run's file: rows 0 and 3 committed with values no simulation gives (so a
  // recomputed row would show), the others "not run".
  const st::StudyConfig c = st::read_study_config(cfg);
  const st::Design d = st::make_design(c.design, c.factors);
  const cvsid::results::StudyLayout l = st::layout_of(c, d);
  {
    File f = File::create(out + ".part", {"test", "test_study_runner", c.resolved, {}});
    cvsid::results::create_study(f, l);
    const std::vector<std::size_t> rows{0, 3};
    const std::vector<double> marks{-1, -2, -3, -4};
    const std::vector<RowStatus> ok{RowStatus::Ok, RowStatus::Ok};
    cvsid::results::write_study_rows(f, rows, marks, ok, 2);
  }
  std::vector<std::string> lines;
  st::StudyRun r = run_of(cfg, out, &lines);
  r.resume = true;
  r.batch = 3;
  const st::StudySummary s1 = st::run_study(r);
  EXPECT_EQ(s1.resumed, 2u);
  EXPECT_EQ(s1.computed, 4u);
  EXPECT_FALSE(fs::exists(out + ".part"));  // renamed onto out on completion
  bool said = false;
  for (const auto& line : lines) said = said || line.find("resuming: 2 done") != std::string::npos;
  EXPECT_TRUE(said);
  const std::vector<double> a = outputs_of(ref), b = outputs_of(out);
  ASSERT_EQ(a.size(), 12u);
  ASSERT_EQ(b.size(), 12u);
  for (std::size_t i = 0; i < 6; ++i)
    for (std::size_t q = 0; q < 2; ++q) {
      if (i == 0 || i == 3)
        EXPECT_EQ(b[i * 2 + q], i == 0 ? -1.0 - q : -3.0 - q) << i;  // kept, not recomputed
      else
        EXPECT_EQ(b[i * 2 + q], a[i * 2 + q]) << i;  // the uninterrupted run's value, bit for bit
    }

  // Resuming a finished file computes nothing and leaves its rows as they are.
  const st::StudySummary s2 = st::run_study(r);
  EXPECT_EQ(s2.resumed, 6u);
  EXPECT_EQ(s2.computed, 0u);
  EXPECT_EQ(outputs_of(out), b);
}

TEST(StudyRunner, TwoRanksGiveTheSingleProcessFile) {
  const fs::path cfg = write("runner_ranks.toml", kStudy);
  const std::string one = (out_dir() / "runner_one.h5").string(), two = (out_dir() / "runner_two.h5").string();
  fs::remove(one), fs::remove(two);
  st::run_study(run_of(cfg, one));
  const st::StudySummary r1 = st::run_study(run_of(cfg, two), SequentialRank(1, 2));
  EXPECT_EQ(r1.computed, 3u);  // samples 1, 3, 5
  EXPECT_TRUE(fs::exists(two + ".rank1"));
  EXPECT_FALSE(fs::exists(two));
  const st::StudySummary r0 = st::run_study(run_of(cfg, two), SequentialRank(0, 2));
  EXPECT_EQ(r0.computed, 3u);  // samples 0, 2, 4
  EXPECT_FALSE(fs::exists(two + ".rank0"));
  EXPECT_FALSE(fs::exists(two + ".rank1"));
  expect_same_study(one, two);
}

TEST(StudyRunner, LanesStudyGivesTheSameNumbersForAnyRankCountOrBatchSize) {
  // Model D on its default integrator, the lanes kernel: a sample's numbers depend (within the
  // tolerance) on its pack-mates, so ranks own whole units of sample_unit samples and batches end
  // on unit boundaries. Source: the single-process run with the default batch size; three ranks
  // with batches of 3 must give it bit for bit. 21 samples: several units, the last one partial.
  const fs::path cfg = write("runner_lanes.toml", R"(model = "closed-loop"
[protocol]
builtin = "rest"
duration_s = 8
[parameters]
K2 = [0.3, 0.6]
T1 = [1.0, 2.0]
[design]
type = "lhs"
N = 21
[[outputs]]
kind = "sbp"
at_s = [8]
[[outputs]]
kind = "mean"
observable = "p_ao"
)");
  const st::StudyConfig c = st::read_study_config(cfg);
  ASSERT_EQ(c.solver.integrator, cvsid::Integrator::lanes);  // study.hpp: the closed-loop default
  const std::size_t unit = st::sample_unit(c);
  EXPECT_GT(unit, 1u);
  const std::string one = (out_dir() / "runner_lanes_one.h5").string(), three = (out_dir() / "runner_lanes_three.h5").string();
  fs::remove(one), fs::remove(three);
  st::StudyRun r = run_of(cfg, one);
  r.batch = 0;
  st::run_study(r);
  r.out = three;
  r.batch = 3;
  std::size_t computed = 0;
  for (int k : {2, 1, 0}) {  // rank 0 last: it merges
    const st::StudySummary s = st::run_study(r, SequentialRank(k, 3));
    std::size_t owned = 0;
    for (std::size_t i = 0; i < 21; ++i) owned += (i / unit) % 3 == static_cast<std::size_t>(k);
    EXPECT_EQ(s.computed, owned) << "rank " << k;
    computed += s.computed;
  }
  EXPECT_EQ(computed, 21u);
  expect_same_study(one, three);
  for (auto v : File::open(one, Mode::ReadOnly).read_ints("/study/status").data)
    EXPECT_EQ(v, static_cast<std::int64_t>(RowStatus::Ok));
}

TEST(StudyRunner, EveryFailedSampleStillWritesTheStatusesAndThrows) {
  // Tsys within [0.8, 0.9] s breaks Tsys < T = 0.8 s of the default heart rate (docs/limits.md):
  // every sample is Invalid, none simulated.
  std::string failing = kStudy;
  const std::string factors = "K_Sao = [4e8, 5e8]\nR_Sar = [1e8, 1.5e8]\n";
  failing.replace(failing.find(factors), factors.size(), "Tsys = [0.8, 0.9]\n");
  const fs::path cfg = write("runner_failed.toml", failing);
  const std::string out = (out_dir() / "runner_failed.h5").string();
  fs::remove(out);
  EXPECT_THROW(st::run_study(run_of(cfg, out)), cvsid::InputError);
  const auto s = File::open(out, Mode::ReadOnly).read_ints("/study/status").data;
  ASSERT_EQ(s.size(), 6u);
  for (auto v : s) EXPECT_EQ(v, static_cast<std::int64_t>(RowStatus::Invalid));
}

}  // namespace
