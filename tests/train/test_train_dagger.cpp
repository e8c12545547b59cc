// DAgger on a real procedural scene: an untrained policy errs, every erring state is recorded with
// the expert's macro-action as its label, and the aggregate is a corpus the trainer can read and
// lay out with the same task code.
#include "synthetic.hpp"

#include "insightmap/spatial/expert.hpp"
#include "insightmap/tasks/packed_adapter.hpp"
#include "insightmap/train/trainer.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <sstream>

using namespace insightmap;
using namespace insightmap::train;
namespace fs = std::filesystem;

namespace {
// One DAgger episode of at most 3 steps on procedural scene 0, the micro model on a synthetic
// corpus in `dir`, with the input map variant `map_variant`.
TrainConfig dagger_config(const fs::path& dir, const char* map_variant) {
  fs::remove_all(dir);
  fixtures::write_synthetic_corpus((dir / "corpus").string(), 24);
  auto j = fixtures::micro_train_config((dir / "corpus").string(), (dir / "out").string());
  j["vae"]["steps"] = 0;
  j["dagger"] = {{"episodes", 1}, {"max_steps", 3}, {"scene_first", 0}, {"scene_last", 0}, {"seed", 5}};
  j["corpus"]["build"] = {{"nav_current_px", 56}, {"nav_view_px", 28}, {"nav_max_history_views", 4}};
  j["task"]["map_variant"] = map_variant;
  return TrainConfig::from_json(j);
}
}  // namespace

TEST(Dagger, UntrainedPolicyIsRelabelledByTheExpert) {
  const fs::path dir = fs::temp_directory_path() / ("train_dagger_" + std::to_string(::getpid()));
  const TrainConfig cfg = dagger_config(dir, "full");
  std::ostringstream log;
  RunOptions o;
  o.progress = false;
  Trainer t(cfg, log, o);
  const tasks::TaskConfig task = tasks::task_config_for_model(cfg.task, t.model().cfg);
  const DaggerReport r = run_dagger(cfg, t.model(), t.vae(), t.tokenizer(), task, (dir / "dagger").string(), log);
  EXPECT_EQ(r.episodes, 1);
  EXPECT_GE(r.steps, 1);
  EXPECT_LE(r.steps, 3);
  EXPECT_LE(r.errors, r.steps);
  ASSERT_GT(r.errors, 0) << "an untrained micro model should not produce the expert's actions";
  data::Dataset agg((dir / "dagger").string());
  ASSERT_EQ(agg.size(), static_cast<std::size_t>(r.errors));
  for (std::size_t i = 0; i < agg.size(); ++i) {
    const data::Example ex = agg.get(i);
    EXPECT_EQ(ex.task, tasks::TaskKind::navigation);
    EXPECT_TRUE(ex.meta.value("dagger", false));
    EXPECT_FALSE(ex.target_map.empty());
    EXPECT_GE(ex.action.steps, 1);
    // the trainer can lay it out for training
    const tasks::Context c = t.context_of(ex);
    EXPECT_TRUE(c.has_targets());
  }
  // record "all": every visited state is recorded, erring or not; the same rollout otherwise.
  TrainConfig all = cfg;
  all.dagger.record = "all";
  const DaggerReport ra = run_dagger(all, t.model(), t.vae(), t.tokenizer(), task, (dir / "dagger-all").string(), log);
  EXPECT_EQ(ra.steps, r.steps);
  EXPECT_EQ(ra.errors, r.errors);
  EXPECT_EQ(data::Dataset((dir / "dagger-all").string()).size(), static_cast<std::size_t>(ra.steps));
  fs::remove_all(dir);
}

// B1 (blank input map): the policy reads the blank canvas the trainer feeds it, while the relabelled
// target m_{t+1} stays the real map, as the corpus' targets are; the trainer lays the records out.
TEST(Dagger, BlankMapAblationRecordsBlankInputsAndRealTargets) {
  const fs::path dir = fs::temp_directory_path() / ("train_dagger_b1_" + std::to_string(::getpid()));
  const TrainConfig cfg = dagger_config(dir, "blank");
  std::ostringstream log;
  RunOptions o;
  o.progress = false;
  Trainer t(cfg, log, o);
  const tasks::TaskConfig task = tasks::task_config_for_model(cfg.task, t.model().cfg);
  ASSERT_EQ(task.map_variant, tasks::MapVariant::blank);
  const DaggerReport r = run_dagger(cfg, t.model(), t.vae(), t.tokenizer(), task, (dir / "dagger").string(), log);
  ASSERT_GT(r.errors, 0);
  data::Dataset agg((dir / "dagger").string());
  for (std::size_t i = 0; i < agg.size(); ++i) {
    const data::Example ex = agg.get(i);
    EXPECT_EQ(ex.map.variant, tasks::MapVariant::blank);
    EXPECT_EQ(cv::countNonZero(ex.map.rgb.reshape(1) != 255), 0) << "the input map must be the blank canvas";
    EXPECT_GT(cv::countNonZero(ex.target_map.reshape(1) != 255), 0) << "the target map must show the scene";
    EXPECT_TRUE(t.context_of(ex).has_targets());
  }
  fs::remove_all(dir);
}
