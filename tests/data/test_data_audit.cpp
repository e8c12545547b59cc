// The label audit on real corpora built with each expert: the figures issue 17 reports about the
// legacy expert (turn reversals, STOP without the goal in view) and what the sight expert changes.
#include "insightmap/data/audit.hpp"
#include "insightmap/data/corpus.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <unistd.h>

namespace data = insightmap::data;
namespace fs = std::filesystem;
namespace sp = insightmap::spatial;

namespace {

data::LabelAudit audit_of(const sp::ExpertConfig& expert, const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("insightmap_test_audit_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  data::CorpusConfig c;
  c.seed = 3;
  c.scene_first = 0;
  c.scene_last = 3;
  c.examples = 480;
  c.nav_fraction = 1.0;
  c.workers = 2;
  c.progress = false;
  c.nav.current_px = 32;  // pixels do not enter the audit; small renders keep the test fast
  c.nav.view_px = 16;
  c.nav.map_px = 32;
  c.nav.max_history_views = 2;
  c.nav.expert = expert;
  data::build_corpus(c, dir.string(), nullptr);
  const data::Dataset ds(dir.string());
  data::LabelAudit a = data::audit_labels(ds);
  fs::remove_all(dir);
  return a;
}

}  // namespace

TEST(LabelAudit, SightExpertFixesWhatTheLegacyExpertGetsWrong) {
  const data::LabelAudit legacy = audit_of(sp::ExpertConfig::legacy(), "legacy");
  const data::LabelAudit sight = audit_of(sp::ExpertConfig{}, "sight");
  ASSERT_GT(legacy.episodes, 10u);
  ASSERT_GT(sight.episodes, 10u);
  // Every macro label is counted once; shares are shares.
  std::size_t n = 0;
  for (const auto& [k, v] : sight.mix) n += v;
  EXPECT_EQ(n, sight.macros);
  // Conditioning never raises the entropy, and knowing more never lowers the accuracy cap.
  for (const auto* a : {&legacy, &sight}) {
    EXPECT_LE(a->entropy_given_prev, a->entropy + 1e-9);
    EXPECT_LE(a->entropy_given_prev2, a->entropy_given_prev + 1e-9);
    EXPECT_GE(a->prev_acc_cap, a->majority_acc - 1e-9);
    EXPECT_GE(a->prev2_acc_cap, a->prev_acc_cap - 1e-9);
    EXPECT_GE(a->goal_visible_at_stop, 0.0) << "the corpus replay records goal_pixel_share";
  }
  // The legacy expert: a fifth or more of its turns undo the previous one, and at STOP the goal
  // is often out of view (issue 17 measured 32 % and 27 % on the shipped corpus).
  EXPECT_GT(legacy.turn_reversal_share, 0.2);
  EXPECT_LT(legacy.goal_visible_at_stop, 0.9);
  EXPECT_FALSE(legacy.failed_gates().empty());
  // The sight expert: far fewer reversals, the goal in view at STOP in > 90 % of episodes.
  EXPECT_LT(sight.turn_reversal_share, 0.6 * legacy.turn_reversal_share);
  EXPECT_GT(sight.goal_visible_at_stop, 0.9);
  const nlohmann::json j = sight.to_json();
  for (const char* k : {"mix", "single_step_share", "turn_reversal_share", "goal_visible_at_stop", "entropy_given_prev_nats",
                        "failed_gates"})
    EXPECT_TRUE(j.contains(k)) << k;
}
