// The harness: NavMemory reproduces the corpus' training inputs (the drift guard between training
// and serving), the baselines behave as specified, the metrics / report / figures / ablation
// tables carry the fixture metric names and the paper's layout.
#include "insightmap/eval/ablation.hpp"
#include "insightmap/eval/baselines.hpp"
#include "insightmap/eval/figures.hpp"
#include "insightmap/eval/harness.hpp"
#include "insightmap/eval/report.hpp"
#include "insightmap/eval/score_io.hpp"

#include "insightmap/data/navigation.hpp"
#include "insightmap/spatial/procedural.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <unistd.h>

#include <filesystem>

namespace ie = insightmap::eval;
namespace id = insightmap::data;
namespace is = insightmap::spatial;
namespace it = insightmap::tasks;

namespace {

const std::string kMetrics = std::string(INSIGHTMAP_TEST_DATA) + "/metrics";

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && (a.empty() || cv::norm(a, b, cv::NORM_INF) == 0.0);
}

ie::HarnessConfig nav_only_config() {
  ie::HarnessConfig c;
  c.tasks = {it::TaskKind::navigation};
  return c;
}

// One shared small benchmark scene (val_unseen seed 9) with 3 episodes.
const ie::BenchScene& bench() {
  static const ie::BenchScene bs = ie::make_bench_scene(9, 3, 0, nav_only_config());
  return bs;
}

std::vector<std::string> keys_of(const nlohmann::json& o) {
  std::vector<std::string> k;
  for (auto it = o.begin(); it != o.end(); ++it) k.push_back(it.key());
  return k;
}

}  // namespace

// The drift guard: the closed loop, fed the expert's actions, presents the policy with exactly the
// inputs data::replay_navigation writes into the training corpus (maps pixel for pixel, history
// views and their labels, current view).
TEST(NavMemory, ClosedLoopReproducesCorpusReplay) {
  const ie::BenchScene& bs = bench();
  const ie::HarnessConfig cfg = nav_only_config();
  ASSERT_FALSE(bs.episodes.empty());
  const id::NavEpisode& ep = bs.episodes.front();
  std::vector<id::Example> corpus;
  id::replay_navigation(*bs.scene, *bs.sim, ep, cfg.nav, "val_unseen", -1,
                        [&](id::Example&& ex) { corpus.push_back(std::move(ex)); });
  ASSERT_GE(corpus.size(), 3u);
  std::vector<it::NavigationInput> seen;
  auto expert = ie::make_expert_policy(cfg.nav);
  const ie::EpisodeRecord rec = ie::run_nav_episode(bs, ep, ep.episode.instruction_text, *expert, cfg, false, 1,
                                                    [&](int, const it::NavigationInput& in) { seen.push_back(in); });
  ASSERT_EQ(seen.size(), corpus.size());
  for (std::size_t t = 0; t < corpus.size(); ++t) {
    const id::Example& ex = corpus[t];
    const it::NavigationInput& in = seen[t];
    EXPECT_EQ(in.instruction, ex.instruction) << t;
    EXPECT_TRUE(same_pixels(in.map.rgb, ex.map.rgb)) << "map m_t differs at step " << t;
    EXPECT_EQ(in.map.drawn_labels, ex.map.drawn_labels) << t;
    EXPECT_EQ(in.map.variant, ex.map.variant) << t;
    EXPECT_TRUE(same_pixels(in.current, ex.current)) << "o_t differs at step " << t;
    ASSERT_EQ(in.history.size(), ex.views.size()) << t;
    for (std::size_t h = 0; h < ex.views.size(); ++h) {
      EXPECT_EQ(in.history[h].label, ex.views[h].label) << t << "/" << h;
      EXPECT_TRUE(same_pixels(in.history[h].rgb, ex.views[h].rgb)) << t << "/" << h;
      EXPECT_LT((in.history[h].position_world - ex.views[h].position_world).norm(), 1e-6f);
    }
    EXPECT_EQ(rec.steps[t].decision.action, ex.action) << "the expert's macro-action differs at step " << t;
  }
  // Some later step really has history and numbered markers on its map.
  EXPECT_FALSE(seen.back().history.empty());
  EXPECT_FALSE(seen.back().map.drawn_labels.empty());
  EXPECT_EQ(rec.metrics.sr, 1.0);

  // The training target m_{t+1}: the memory after the macro-action, drawn with step t's markers.
  it::NavMemory mem(ie::memory_config_for(cfg.nav));
  const auto macros = it::group_actions(ep.actions, cfg.nav.macro);
  ASSERT_EQ(macros.size(), corpus.size());
  mem.add_position(ep.trajectory[0].position);
  mem.observe_in(*bs.sim, ep.trajectory[0]);
  for (std::size_t t = 0; t < macros.size(); ++t) {
    const it::MapSpec spec = it::map_spec(mem.history(), cfg.nav.map_variant);
    if (macros[t].action.type != is::Action::stop) {
      for (int k = 1; k <= macros[t].action.steps; ++k)
        mem.add_position(ep.trajectory[static_cast<std::size_t>(macros[t].first + k)].position);
      mem.observe_in(*bs.sim, ep.trajectory[static_cast<std::size_t>(macros[t].first + macros[t].action.steps)]);
    }
    EXPECT_TRUE(same_pixels(mem.render_map(spec).rgb, corpus[t].target_map)) << "m_{t+1} differs at step " << t;
  }
  // Issue 18: past frames are held at the history view size, only the current one at full size.
  const auto& cam = bs.sim->intrinsics();
  const std::size_t px = static_cast<std::size_t>(cfg.nav.view_px);
  EXPECT_EQ(mem.image_bytes(), static_cast<std::size_t>(cam.width * cam.height * 3) +
                                   static_cast<std::size_t>(mem.num_states()) * px * px * 3);
}

TEST(NavMemory, RejectsUseBeforeObservationAndBadImages) {
  it::NavMemory m(ie::memory_config_for(id::NavConfig{}));
  EXPECT_THROW(m.input("go"), std::logic_error);
  EXPECT_THROW(m.observe(cv::Mat(), cv::Mat(), {}, Eigen::Isometry3f::Identity(), {}), std::invalid_argument);
  const cv::Mat rgb(8, 8, CV_8UC3, cv::Scalar(1, 2, 3));
  EXPECT_THROW(m.observe(rgb, cv::Mat(4, 4, CV_32FC1), {}, Eigen::Isometry3f::Identity(), {}), std::invalid_argument);
}

TEST(Baselines, ExpertSucceedsForwardStopsRandomIsSeeded) {
  const ie::BenchScene& bs = bench();
  const ie::HarnessConfig cfg = nav_only_config();
  auto expert = ie::make_expert_policy(cfg.nav);
  auto forward = ie::make_forward_policy(cfg.nav.macro);
  std::vector<const id::NavEpisode*> eps;
  for (const auto& e : bs.episodes) eps.push_back(&e);
  const auto freq = ie::expert_macro_frequencies(eps, cfg.nav.macro);
  ASSERT_EQ(freq.size(), 10u);
  EXPECT_GT(freq[0], 0.0);  // every expert episode ends with STOP
  auto random = ie::make_random_policy(freq, cfg.nav.macro);
  for (const auto& ep : bs.episodes) {
    const auto e = ie::run_nav_episode(bs, ep, ep.episode.instruction_text, *expert, cfg, false, 3);
    EXPECT_EQ(e.metrics.sr, 1.0) << ep.episode.episode_id;
    EXPECT_LT(e.metrics.ne, 3.0);
    const auto f = ie::run_nav_episode(bs, ep, ep.episode.instruction_text, *forward, cfg, false, 3);
    // Forward-only moves straight until a move is blocked, then stops (or runs out of steps).
    for (std::size_t s = 0; s + 1 < f.steps.size(); ++s)
      EXPECT_EQ(f.steps[s].decision.action.type, is::Action::move_forward);
    if (f.trace.stop_called) {
      EXPECT_TRUE(f.steps[f.steps.size() - 2].collided);
    }
    const auto r1 = ie::run_nav_episode(bs, ep, ep.episode.instruction_text, *random, cfg, false, 11);
    const auto r2 = ie::run_nav_episode(bs, ep, ep.episode.instruction_text, *random, cfg, false, 11);
    ASSERT_EQ(r1.trace.positions.size(), r2.trace.positions.size());
    EXPECT_EQ(r1.metrics.ne, r2.metrics.ne);
  }
  EXPECT_EQ(ie::macro_of_index(0, 3), (it::MacroAction{is::Action::stop, 1}));
  EXPECT_EQ(ie::macro_of_index(6, 3), (it::MacroAction{is::Action::turn_left, 3}));
  EXPECT_THROW(ie::macro_of_index(10, 3), std::invalid_argument);
}

TEST(Baselines, MostFrequentAnswerBreaksTiesBySmallestString) {
  std::vector<id::Example> exs(5);
  exs[0].answers = {"two"};
  exs[1].answers = {"red"};
  exs[2].answers = {"two", "2"};
  exs[3].answers = {"red"};
  exs[4].answers = {"blue"};
  EXPECT_EQ(ie::most_frequent_answer(exs), "red");  // tie red/two: the smaller string
  EXPECT_EQ(ie::most_frequent_answer({}), "");
}

TEST(Harness, MetricsReportAndFiguresCarryFixtureNames) {
  const ie::BenchScene& bs = bench();
  ie::HarnessConfig cfg = nav_only_config();
  cfg.scene_seeds = {9};
  ie::HarnessResult r;
  r.config = cfg;
  r.scene_seeds = {9};
  auto expert = ie::make_expert_policy(cfg.nav);
  for (std::size_t i = 0; i < bs.episodes.size(); ++i) {
    const auto& ep = bs.episodes[i];
    r.episodes.push_back(ie::run_nav_episode(bs, ep, ep.episode.instruction_text, *expert, cfg, i == 0, 5));
  }
  // Two QA and one SQA record, one grounding record.
  r.questions.push_back({"mfa", "qa", "q1", "s", "what colour is the sofa?", "red", "colour", {"red"}, 0.0});
  r.questions.push_back({"mfa", "qa", "q2", "s", "how many chairs?", "red", "count", {"two", "2"}, 0.0});
  r.questions.push_back({"mfa", "sqa", "q3", "s", "what is on my left?", "sofa", "dir", {"sofa"}, 0.0});
  ie::GroundRecord g;
  g.policy = "random-box";
  g.item.pred = {0, 0, 2, 1, 1, 1};
  g.item.gt = {0, 0, 2, 1, 1, 1};
  g.result = ie::evaluate_ground_item(g.item);
  r.grounding.push_back(g);
  r.metrics = ie::compute_metrics(r);
  const std::string split = cfg.split_label();
  EXPECT_EQ(split, "seeds_9-9");

  const nlohmann::json nav_fx = ie::read_json_file(kMetrics + "/nav_expected.json")["mean"];
  const nlohmann::json& nav = r.metrics["nav_all"][split]["expert"];
  for (const auto& k : keys_of(nav_fx)) EXPECT_TRUE(nav.contains(k)) << "nav metric " << k;
  EXPECT_EQ(nav["SR"].get<double>(), 1.0);
  EXPECT_EQ(nav["count"].get<int>(), 3);
  const nlohmann::json qa_fx = ie::read_json_file(kMetrics + "/qa_expected.json")["leo"];
  for (const auto& k : keys_of(qa_fx))
    if (k != "per_item") {
      EXPECT_TRUE(r.metrics["qa"][split]["mfa"]["leo"].contains(k)) << "qa metric " << k;
    }
  EXPECT_DOUBLE_EQ(r.metrics["qa"][split]["mfa"]["leo"]["EM"].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(r.metrics["sqa"][split]["mfa"]["raw"]["EM"].get<double>(), 1.0);
  const nlohmann::json g_fx = ie::read_json_file(kMetrics + "/ground_expected.json");
  const nlohmann::json& gm = r.metrics["ground"][split]["random-box"];
  for (const char* k : {"raw", "refined", "count"}) EXPECT_TRUE(gm.contains(k)) << k;
  for (const auto& k : keys_of(g_fx["raw"])) EXPECT_EQ(gm["raw"][k].get<double>(), 1.0) << k;

  const std::string md = ie::report_markdown(r.metrics, "t");
  for (const char* h : {"Table I", "(a) R2R", "(b) RxR", "Table II", "Table III", "Table IV", "NE↓ | OS↑ | SR↑ | SPL↑",
                        "Shortest-path expert"})
    EXPECT_NE(md.find(h), std::string::npos) << h;

  const auto dir = std::filesystem::temp_directory_path() / ("im_harness_report_" + std::to_string(::getpid()));
  const auto files = ie::write_report(r, dir.string());
  ASSERT_GE(files.size(), 6u);
  bool traj = false;
  for (const auto& f : files) {
    EXPECT_TRUE(std::filesystem::is_regular_file(f)) << f;
    if (f.find("trajectory_") != std::string::npos) {
      traj = true;
      const cv::Mat png = cv::imread(f);
      EXPECT_GT(png.cols, 300);
      EXPECT_GT(png.rows, 300);
      cv::Scalar mean, sd;
      cv::meanStdDev(png, mean, sd);
      EXPECT_GT(sd[0], 10.0);  // not a blank canvas
    }
  }
  EXPECT_TRUE(traj);
  EXPECT_EQ(ie::read_json_file((dir / "metrics.json").string()), r.metrics);
  std::filesystem::remove_all(dir);
  EXPECT_THROW(ie::trajectory_figure(r.episodes[1]), std::invalid_argument);  // recorded without frames
}

TEST(Harness, ParsesArgumentsAndRejectsBadOnes) {
  EXPECT_EQ(ie::parse_scene_seeds("100-102"), (std::vector<std::uint64_t>{100, 101, 102}));
  EXPECT_EQ(ie::parse_scene_seeds("7"), (std::vector<std::uint64_t>{7}));
  EXPECT_THROW(ie::parse_scene_seeds("5-3"), std::invalid_argument);
  EXPECT_THROW(ie::parse_scene_seeds("a-3"), std::invalid_argument);
  EXPECT_EQ(ie::parse_task_list("nav, ground").size(), 2u);
  EXPECT_THROW(ie::parse_task_list("nav,qa2"), std::invalid_argument);
  EXPECT_EQ(ie::parse_baseline_list("random,expert,random").size(), 2u);
  try {
    ie::parse_baseline_list("random,oracle");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'oracle'"), std::string::npos);
  }
  ie::HarnessConfig c;
  c.split = "test";
  EXPECT_THROW(c.validate(), std::invalid_argument);
  ie::HarnessConfig nb;
  nb.baselines = {"blind"};
  nb.tasks = {it::TaskKind::navigation};
  EXPECT_THROW(ie::run_harness(nb, nullptr), std::invalid_argument);  // blind needs a checkpoint
}

TEST(Ablation, TablesFollowNamesAndTrainConfig) {
  auto metrics = [](double sr) {
    return nlohmann::json{{"nav_r2r", {{"val_unseen", {{"model", {{"SR", sr}, {"SPL", sr / 2}, {"NE", 4.0}, {"OS", 0.7}}}}}}}};
  };
  auto state = [](bool frozen, bool map_loss, const char* variant, nlohmann::json weights, bool dagger) {
    nlohmann::json st = {{"train_config",
                          {{"ablation", {{"gen_frozen", frozen}, {"weights", weights}}},
                           {"loss", {{"map_loss", map_loss}}},
                           {"task", {{"map_variant", variant}}}}},
                         {"stages_done", dagger ? nlohmann::json{"nav", "dagger"} : nlohmann::json{"nav"}}};
    return st;
  };
  std::vector<ie::AblationRun> runs = {
      {"A1", "d1", metrics(0.5), state(true, false, "full", {{"nav", 1.0}}, true)},
      {"b1", "d2", metrics(0.4), state(false, true, "blank", {{"nav", 1.0}}, true)},
      {"A2", "d5", metrics(0.55),
       {{"train_config", {{"ablation", {{"gen_branch", "trainable"}}}, {"loss", {{"map_loss", false}}}}}}},
      {"C2", "d3", metrics(0.6), state(false, true, "full", {{"nav", 0.65}, {"ground", 0.1}}, true)},
      {"mine", "d4", metrics(0.3), nullptr}};
  const auto j = ie::ablation_json(runs, "val_unseen");
  const auto& t = j["tables"];
  ASSERT_EQ(t["A"].size(), 2u);
  EXPECT_EQ(t["A"][0]["gen_module"], "Frozen");
  EXPECT_EQ(t["A"][0]["map_loss"], "Off");
  EXPECT_EQ(t["A"][1]["gen_module"], "Trainable");  // insightmap-train's "gen_branch" spelling
  ASSERT_EQ(t["B"].size(), 1u);
  EXPECT_EQ(t["B"][0]["map_input"], "Blank");
  EXPECT_EQ(t["B"][0]["location_ids"], "No");
  ASSERT_EQ(t["C"].size(), 1u);
  EXPECT_EQ(t["C"][0]["VG"], "✓");
  EXPECT_EQ(t["C"][0]["VQA"], "–");
  EXPECT_EQ(t["C"][0]["DAgger"], "✓");
  ASSERT_EQ(t["other"].size(), 1u);
  EXPECT_EQ(t["other"][0]["gen_module"], "?");
  const std::string md = ie::ablation_markdown(j);
  EXPECT_NE(md.find("| A1 | Frozen | Off | 50.0 | 25.0 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| C2 | ✓ | ✓ | – | ✓ | 4.00 | 70.0 | 60.0 | 30.0 |"), std::string::npos) << md;
  EXPECT_EQ(ie::parse_checkpoint_list("a=/x,b=/y").size(), 2u);
  EXPECT_THROW(ie::parse_checkpoint_list("a=/x,a=/y"), std::invalid_argument);
  EXPECT_THROW(ie::parse_checkpoint_list("a"), std::invalid_argument);
}
