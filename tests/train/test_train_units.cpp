// Unit tests of train/: config parsing and validation, the lr schedule, the optimiser's state
// restore, the mixture stream (deterministic, weights, resumable) and the
// loss-curve figure.
#include "insightmap/train/config.hpp"
#include "insightmap/train/mixture.hpp"
#include "insightmap/train/optim.hpp"
#include "insightmap/train/probe.hpp"
#include "insightmap/train/progress.hpp"

#include "insightmap/model/adamw.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <sstream>

using namespace insightmap;
using namespace insightmap::train;

namespace {
nlohmann::json minimal() { return {{"model_config", "m.json"}, {"corpus", {{"dir", "c"}}}}; }

std::string error_of(const nlohmann::json& j) {
  try {
    TrainConfig::from_json(j);
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(TrainConfig, DefaultsAreThePapersAndRoundTrip) {
  const TrainConfig c = TrainConfig::from_json(minimal());
  EXPECT_FLOAT_EQ(c.loss.lambda_ce, 3.f);
  EXPECT_FLOAT_EQ(c.loss.lambda_map, 1.f);
  EXPECT_TRUE(c.loss.map_loss);
  EXPECT_FALSE(c.ablation.gen_frozen);
  EXPECT_EQ(c.ablation.mixture, "C4");
  EXPECT_NEAR(c.ablation.weights.at("nav"), 0.65, 1e-12);
  const TrainConfig back = TrainConfig::from_json(c.to_json());
  EXPECT_EQ(back.to_json(), c.to_json());
}

TEST(TrainConfig, RejectsUnknownKeysAndBadValuesNamingThem) {
  auto j = minimal();
  j["optim"] = {{"lr", 1e-3}, {"learning_rate", 1}};
  EXPECT_NE(error_of(j).find("optim.learning_rate"), std::string::npos) << error_of(j);
  j = minimal();
  j["batch"] = {{"accum", 0}};
  EXPECT_NE(error_of(j).find("batch.accum = 0"), std::string::npos) << error_of(j);
  j = minimal();
  j["ablation"] = {{"mixture", "C9"}};
  EXPECT_NE(error_of(j).find("unknown mixture 'C9'; known: C0, C1, C2, C3, C4"), std::string::npos) << error_of(j);
  j = minimal();
  j["ablation"] = {{"gen_branch", "half"}};
  EXPECT_NE(error_of(j).find("'half'"), std::string::npos) << error_of(j);
  j = minimal();
  j["task"] = {{"map_variant", "dotted"}};
  EXPECT_NE(error_of(j).find("dotted"), std::string::npos) << error_of(j);
  j = minimal();
  j["dagger"] = {{"record", "some"}};
  EXPECT_NE(error_of(j).find("dagger.record = some"), std::string::npos) << error_of(j);
  j = minimal();
  j["dagger"] = {{"share", 1.5}};
  EXPECT_NE(error_of(j).find("dagger.share = 1.5"), std::string::npos) << error_of(j);
}

TEST(TrainConfig, AblationSwitches) {
  auto j = minimal();
  j["ablation"] = {{"gen_branch", "frozen"}, {"mixture", "C2"}};
  j["loss"] = {{"map_loss", false}};
  j["task"] = {{"map_variant", "blank"}};
  const TrainConfig c = TrainConfig::from_json(j);
  EXPECT_TRUE(c.ablation.gen_frozen);
  EXPECT_FALSE(c.loss.map_loss);
  EXPECT_EQ(c.task.map_variant, tasks::MapVariant::blank);
  EXPECT_EQ(c.ablation.weights.count("qa"), 0u);
  EXPECT_EQ(c.ablation.weights.count("ground"), 1u);
  EXPECT_EQ(mixture_weights("C0").size(), 1u);
  EXPECT_EQ(mixture_weights("C3").count("sqa"), 1u);
  EXPECT_EQ(mixture_weights("C3").count("ground"), 0u);
  EXPECT_EQ(mixture_weights("C4").size(), 4u);
  EXPECT_FALSE(mixture_uses_dagger("C0"));
  EXPECT_TRUE(mixture_uses_dagger("C1"));
}

TEST(TrainConfig, DiffNamesTheChangedKeys) {
  auto a = TrainConfig::from_json(minimal()).to_json();
  auto b = a;
  b["optim"]["lr"] = 0.5;
  EXPECT_NE(config_diff(a, b).find("optim.lr"), std::string::npos);
  EXPECT_EQ(config_diff(a, a), "");
}

TEST(Schedule, WarmupThenCosineToTheFloor) {
  const float peak = 1e-3f;
  EXPECT_FLOAT_EQ(lr_at(0, 100, peak, 10, 0.1f), peak * 0.1f);
  EXPECT_FLOAT_EQ(lr_at(9, 100, peak, 10, 0.1f), peak);
  EXPECT_FLOAT_EQ(lr_at(10, 100, peak, 10, 0.1f), peak);
  EXPECT_NEAR(lr_at(99, 100, peak, 10, 0.1f), peak * 0.1f, 1e-9);
  // halfway through the decay: the mean of peak and floor
  EXPECT_NEAR(lr_at(10 + 89 / 2, 100, peak, 10, 0.f), 0.5f * peak, 0.02f * peak);
  for (int s = 10; s < 99; ++s) EXPECT_GE(lr_at(s, 100, peak, 10, 0.1f), lr_at(s + 1, 100, peak, 10, 0.1f));
}

TEST(Optimiser, RestoredStateStepsLikeTheOriginal) {
  model::ParamStore b;
  b.declare("w", {4, 3});
  b.declare("bias", {3});
  b.declare("frozen", {2}, false);
  b.finalize();
  std::mt19937 rng(1);
  std::normal_distribution<float> n(0, 1);
  for (auto& v : b.values()) v = n(rng);
  const float frozen0 = b.vec(b.at("frozen"))[0];
  model::AdamWConfig cfg;
  cfg.lr = 1e-2f;
  cfg.weight_decay = 0.1f;
  cfg.decay_1d = false;
  AdamW mine(b, cfg);
  for (int step = 0; step < 4; ++step) {
    for (auto& g : b.grads()) g = n(rng);
    mine.step(b);
  }
  EXPECT_EQ(b.vec(b.at("frozen"))[0], frozen0);  // the frozen tensor never moved
  // restoring the state and stepping equals stepping the original, bit for bit
  AdamW copy(b, cfg);
  copy.set_state(mine.steps(), mine.first_moment(), mine.second_moment());
  model::ParamStore c = b;
  for (size_t i = 0; i < b.grads().size(); ++i) b.grads()[i] = c.grads()[i] = 0.5f;
  mine.step(b);
  copy.step(c);
  EXPECT_EQ(b.values(), c.values());
  EXPECT_EQ(copy.steps(), 5);
  EXPECT_THROW(copy.set_state(1, std::vector<float>(3), std::vector<float>(3)), std::runtime_error);
  EXPECT_THROW(copy.set_state(-1, mine.first_moment(), mine.second_moment()), std::runtime_error);
}

TEST(Mixture, DeterministicWeightedAndResumable) {
  std::map<std::string, std::vector<ItemRef>> pools;
  for (std::size_t i = 0; i < 50; ++i) pools["nav"].push_back({0, i});
  for (std::size_t i = 50; i < 60; ++i) pools["qa"].push_back({0, i});
  const std::map<std::string, double> w = {{"nav", 0.75}, {"qa", 0.25}, {"ground", 1.0}};  // no ground pool
  MixtureStream a(pools, w, 9), b(pools, w, 9);
  std::map<std::string, int> counts;
  std::vector<ItemRef> first;
  for (int i = 0; i < 4000; ++i) {
    std::string t;
    const ItemRef r = a.peek(&t);
    EXPECT_EQ(r, b.peek());
    ++counts[t];
    if (i < 50) first.push_back(r);
    a.advance();
    b.advance();
  }
  EXPECT_EQ(counts.count("ground"), 0u);
  EXPECT_NEAR(counts["nav"] / 4000.0, 0.75, 0.03);
  // An epoch of a pool visits every item once.
  MixtureStream only_nav(pools, {{"nav", 1.0}}, 4);
  std::set<std::size_t> seen;
  for (int i = 0; i < 50; ++i, only_nav.advance()) seen.insert(only_nav.peek().index);
  EXPECT_EQ(seen.size(), 50u);
  // Restoring a saved state continues the same stream.
  MixtureStream c(pools, w, 9);
  for (int i = 0; i < 123; ++i) c.advance();
  MixtureStream d(pools, w, 9);
  d.set_state(c.state());
  for (int i = 0; i < 200; ++i, c.advance(), d.advance()) ASSERT_EQ(c.peek(), d.peek());
  EXPECT_THROW(MixtureStream(pools, {{"ground", 1.0}}, 1), std::invalid_argument);
}

// The DAgger states either join the navigation pool (the shipped recipe: 300 states beside 100
// expert examples are 3/4 of the navigation draws) or take a fixed share of the navigation weight.
TEST(Mixture, DaggerStatesPooledOrGivenTheirShare) {
  std::map<std::string, std::vector<ItemRef>> base;
  for (std::size_t i = 0; i < 100; ++i) base["nav"].push_back({0, i});
  for (std::size_t i = 100; i < 150; ++i) base["qa"].push_back({0, i});
  const std::map<std::string, double> w0 = {{"nav", 0.8}, {"qa", 0.2}};
  auto dagger_fraction = [](const MixtureStream& s0) {
    MixtureStream s = s0;
    int dagger = 0, nav = 0;
    for (int i = 0; i < 8000; ++i, s.advance()) {
      std::string t;
      const ItemRef r = s.peek(&t);
      if (t == "qa") continue;
      ++nav;
      dagger += r.source == 1;
    }
    return static_cast<double>(dagger) / nav;
  };
  auto pools = base;
  auto w = w0;
  add_dagger_pool(pools, w, 300, -1.0);
  EXPECT_EQ(pools["nav"].size(), 400u);
  EXPECT_DOUBLE_EQ(w["nav"], 0.8);
  EXPECT_NEAR(dagger_fraction(MixtureStream(pools, w, 3)), 0.75, 0.03);
  pools = base;
  w = w0;
  add_dagger_pool(pools, w, 300, 0.2);
  EXPECT_EQ(pools["nav"].size(), 100u);
  EXPECT_EQ(pools["dagger"].size(), 300u);
  EXPECT_DOUBLE_EQ(w["nav"] + w["dagger"], 0.8);
  EXPECT_NEAR(dagger_fraction(MixtureStream(pools, w, 3)), 0.2, 0.03);
  EXPECT_THROW(add_dagger_pool(pools, w, 3, 1.2), std::invalid_argument);
}

// Not a terminal: one plain line per `every` steps (and the last), no carriage returns; the VAE
// stage names its own numbers and unit. A terminal: one line redrawn with '\r'.
TEST(Progress, FileLogGetsOneLinePerLogEveryStepsWithoutCarriageReturns) {
  std::ostringstream file;
  ProgressBar bar(file, true, /*tty=*/false, /*every=*/3);
  bar.start("vae", 7, 0);
  for (int s = 1; s <= 7; ++s) bar.update(s, {{"loss", 0.5}, {"recon", 0.25}, {"kl", 2.0}}, 12.5, "img/s");
  bar.finish();
  const std::string out = file.str();
  EXPECT_EQ(out.find('\r'), std::string::npos) << out;
  std::vector<std::string> lines;
  std::istringstream in(out);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), 3u) << out;  // steps 3, 6 and the last, 7
  EXPECT_EQ(lines[0].rfind("[vae] 3/7 loss 0.5000 recon 0.2500 kl 2.0000 12.5 img/s elapsed ", 0), 0u) << lines[0];
  EXPECT_EQ(lines[2].rfind("[vae] 7/7 ", 0), 0u) << lines[2];
  EXPECT_EQ(out.find("tok/s"), std::string::npos);
  EXPECT_EQ(out.find(" ce "), std::string::npos);

  std::ostringstream term;
  ProgressBar tty(term, true, /*tty=*/true, /*every=*/3);
  tty.start("nav", 4, 0);
  for (int s = 1; s <= 4; ++s) tty.update(s, {{"loss", 1.0}, {"ce", 0.5}, {"map", 0.25}}, 100, "tok/s");
  tty.finish();
  const std::string t = term.str();
  EXPECT_EQ(std::count(t.begin(), t.end(), '\r'), 4);  // every step redrawn
  EXPECT_EQ(std::count(t.begin(), t.end(), '\n'), 1);  // ended once
  EXPECT_NE(t.find("ce 0.5000 map 0.2500 100 tok/s"), std::string::npos) << t;
}

TEST(Progress, LossCurveIsDrawnAndLogTruncatesOnResume) {
  const auto dir = std::filesystem::temp_directory_path() / ("train_units_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string log_path = (dir / "metrics.jsonl").string();
  {
    MetricsLog log(log_path, -1);
    for (int s = 1; s <= 10; ++s) log.write({{"step", s}, {"loss", 5.0 / s}, {"ce", 1.0 / s}, {"mse", 0.5}});
  }
  MetricsLog resumed(log_path, 6);
  EXPECT_EQ(resumed.records().size(), 6u);
  plot_loss_curve(resumed.records(), (dir / "loss.png").string(), 400, 300);
  const cv::Mat img = cv::imread((dir / "loss.png").string());
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 400);
  // the curves put non-white, non-grey pixels inside the plot
  int coloured = 0;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const auto p = img.at<cv::Vec3b>(y, x);
      coloured += (p[0] != p[1] || p[1] != p[2]);
    }
  EXPECT_GT(coloured, 100);
  EXPECT_EQ(format_duration(245), "4m05s");
  EXPECT_EQ(format_duration(3720), "1h02m");
  std::filesystem::remove_all(dir);
}

// The recipe keys of issue 17: the loss weighting, the joint stage's optimiser, the measurements.
TEST(TrainConfig, RecipeKeysParseValidateAndRoundTrip) {
  auto j = minimal();
  EXPECT_EQ(TrainConfig::from_json(j).loss.length_reweight, "sqrt");  // BAGEL's, the default
  j["loss"] = {{"length_reweight", true}};
  EXPECT_EQ(TrainConfig::from_json(j).loss.length_reweight, "sqrt");
  // written back as true, so checkpoints of configs that said true still compare equal
  EXPECT_EQ(TrainConfig::from_json(j).to_json()["loss"]["length_reweight"], true);
  j["loss"] = {{"length_reweight", false}};
  EXPECT_EQ(TrainConfig::from_json(j).loss.length_reweight, "none");
  j["loss"] = {{"length_reweight", "split"}};
  const TrainConfig split = TrainConfig::from_json(j);
  EXPECT_EQ(split.loss.length_reweight, "split");
  EXPECT_EQ(TrainConfig::from_json(split.to_json()).loss.length_reweight, "split");
  j["loss"] = {{"length_reweight", "half"}};
  EXPECT_NE(error_of(j).find("loss.length_reweight = \"half\""), std::string::npos) << error_of(j);
  j["loss"] = {{"length_reweight", 2}};
  EXPECT_NE(error_of(j).find("loss.length_reweight = 2"), std::string::npos) << error_of(j);

  j = minimal();
  j["nav"] = {{"steps", 10}};
  j["joint"] = {{"steps", 5}, {"continue_optimizer", true}, {"lr", 2e-4}, {"warmup_steps", 3}};
  const TrainConfig c = TrainConfig::from_json(j);
  EXPECT_TRUE(c.joint.continue_optimizer);
  EXPECT_FLOAT_EQ(c.joint.peak_lr(c.optim), 2e-4f);
  EXPECT_EQ(c.joint.warmup(c.optim), 3);
  EXPECT_EQ(TrainConfig::from_json(c.to_json()).to_json(), c.to_json());
  const TrainConfig d = TrainConfig::from_json(minimal());
  EXPECT_FALSE(d.joint.continue_optimizer);
  EXPECT_FLOAT_EQ(d.joint.peak_lr(d.optim), d.optim.lr);  // unset: the stage inherits optim.*
  EXPECT_EQ(d.joint.warmup(d.optim), d.optim.warmup_steps);
  j["joint"]["lr"] = 0;
  EXPECT_NE(error_of(j).find("joint.lr = 0"), std::string::npos) << error_of(j);
  j["joint"]["lr"] = 1e-4;
  j["joint"]["warmup_steps"] = -2;
  EXPECT_NE(error_of(j).find("joint.warmup_steps = -2"), std::string::npos) << error_of(j);
  j["joint"]["warmup_steps"] = 0;
  j["nav"]["steps"] = 0;
  EXPECT_NE(error_of(j).find("joint.continue_optimizer = true"), std::string::npos) << error_of(j);

  j = minimal();
  j["eval"] = {{"nav_probe_states", 300}, {"closed_loop_episodes", 20}};
  EXPECT_EQ(TrainConfig::from_json(j).eval.nav_probe_states, 300);
  EXPECT_EQ(TrainConfig::from_json(j).eval.closed_loop_episodes, 20);
  EXPECT_EQ(TrainConfig::from_json(minimal()).eval.closed_loop_episodes, 0);  // off by default
  j["eval"] = {{"nav_probe_states", -1}};
  EXPECT_NE(error_of(j).find("eval.nav_probe_states = -1"), std::string::npos) << error_of(j);
  j["eval"] = {{"closed_loop_scenes", 0}};
  EXPECT_NE(error_of(j).find("eval.closed_loop_scenes = 0"), std::string::npos) << error_of(j);
  j["eval"] = {{"probes", 3}};
  EXPECT_NE(error_of(j).find("unknown config key 'eval.probes'"), std::string::npos) << error_of(j);
}

// The navigation share of the joint stage's draws can be set to >= 70 % with ablation.weights
// (DAgger states with dagger.share taking part of that navigation weight).
TEST(TrainConfig, NavigationCanTakeSeventyPercentOfTheJointDraws) {
  auto j = minimal();
  j["ablation"] = {{"weights", {{"nav", 0.75}, {"qa", 0.1}, {"sqa", 0.05}, {"ground", 0.1}}}};
  const TrainConfig c = TrainConfig::from_json(j);
  std::map<std::string, std::vector<ItemRef>> pools;
  for (std::size_t i = 0; i < 40; ++i)
    for (const char* t : {"nav", "qa", "sqa", "ground"}) pools[t].push_back({0, i});
  auto w = c.ablation.weights;
  add_dagger_pool(pools, w, 100, 0.3);
  MixtureStream s(pools, w, 5);
  int nav = 0;
  for (int i = 0; i < 10000; ++i, s.advance()) {
    std::string t;
    s.peek(&t);
    nav += t == "nav" || t == "dagger";
  }
  EXPECT_NEAR(nav / 10000.0, 0.75, 0.015);
}

// Probe states: at most ceil(count / episodes) per episode, evenly spaced over its steps, taken
// round by round over the episodes.
TEST(NavProbe, StatesAreSpreadOverEpisodes) {
  std::vector<ProbeCandidate> c;
  std::size_t idx = 0;
  auto episode = [&](const std::string& name, int len) {
    for (int s = len - 1; s >= 0; --s) c.push_back({idx++, name, s});  // out of step order on purpose
  };
  episode("A", 6);  // indices 0..5 hold steps 5..0
  episode("B", 2);  // 6, 7: steps 1, 0
  episode("C", 1);  // 8
  // ceil(5 / 3) = 2 per episode: A steps 1 and 4, B steps 0 and 1, C its only state
  EXPECT_EQ(select_probe_states(c, 5), (std::vector<std::size_t>{4, 7, 8, 1, 6}));
  EXPECT_EQ(select_probe_states(c, 3), (std::vector<std::size_t>{2, 6, 8}));  // one each, mid-episode: A step 3, B step 1
  EXPECT_EQ(select_probe_states(c, 0).size(), 0u);
  EXPECT_EQ(select_probe_states(c, 100).size(), 9u);  // every state, no repeats
  // 120 episodes of 10 states, 300 probe states: 3 per episode at most, 300 distinct states
  std::vector<ProbeCandidate> many;
  for (int e = 0; e < 120; ++e)
    for (int s = 0; s < 10; ++s) many.push_back({static_cast<std::size_t>(e * 10 + s), "ep" + std::to_string(e), s});
  const auto sel = select_probe_states(many, 300);
  ASSERT_EQ(sel.size(), 300u);
  std::map<std::size_t, int> per_episode;
  for (auto i : sel) ++per_episode[i / 10];
  EXPECT_EQ(per_episode.size(), 120u);
  for (const auto& [e, n] : per_episode) EXPECT_LE(n, 3) << e;
  EXPECT_EQ(std::set<std::size_t>(sel.begin(), sel.end()).size(), 300u);
}

TEST(NavProbe, RecallAndConfusionOnAKnownCase) {
  using A = spatial::Action;
  const tasks::MacroConfig macro;  // 3 steps: 10 classes
  const std::vector<tasks::MacroAction> expert = {{A::stop, 1}, {A::stop, 1},        {A::move_forward, 3},
                                                  {A::move_forward, 3}, {A::turn_left, 1}};
  const std::vector<std::optional<tasks::MacroAction>> pred = {
      tasks::MacroAction{A::stop, 1}, tasks::MacroAction{A::move_forward, 1}, tasks::MacroAction{A::move_forward, 3},
      std::nullopt, tasks::MacroAction{A::turn_right, 2}};
  const NavProbeScore s = score_nav_probe(expert, pred, macro);
  ASSERT_EQ(s.classes.size(), 10u);
  EXPECT_EQ(s.classes[0], "stop");
  EXPECT_EQ(s.classes[3], "move forward 75 cm");
  EXPECT_EQ(s.count, 5);
  EXPECT_EQ(s.correct, 2);
  EXPECT_DOUBLE_EQ(s.accuracy(), 0.4);
  EXPECT_DOUBLE_EQ(s.recall(0), 0.5);  // stop: one of two
  EXPECT_DOUBLE_EQ(s.recall(3), 0.5);  // forward 75 cm: one of two (the other unparsed)
  EXPECT_DOUBLE_EQ(s.recall(4), 0.0);  // left 15: predicted right 30
  EXPECT_TRUE(std::isnan(s.recall(1)));  // no support
  EXPECT_EQ(s.confusion[0][0], 1);
  EXPECT_EQ(s.confusion[0][1], 1);   // stop predicted as forward 25 cm
  EXPECT_EQ(s.confusion[3][3], 1);
  EXPECT_EQ(s.confusion[3][10], 1);  // the "unparsed" column
  EXPECT_EQ(s.confusion[4][8], 1);   // left 15 -> right 30 (stop, f1..f3, l1..l3, r1..r3)
  EXPECT_EQ(s.support(0), 2);
  const auto j = s.to_json();
  EXPECT_EQ(j.at("columns").back(), "unparsed");
  EXPECT_EQ(j.at("recall").at("stop"), 0.5);
  EXPECT_TRUE(j.at("recall").at("move forward 25 cm").is_null());
  EXPECT_EQ(j.at("support").at("move forward 75 cm"), 2);
  EXPECT_EQ(j.at("confusion").size(), 10u);
  EXPECT_THROW(score_nav_probe(expert, {}, macro), std::invalid_argument);
  EXPECT_THROW(score_nav_probe({{A::move_forward, 4}}, {std::nullopt}, macro), std::invalid_argument);
}

TEST(Progress, ProbePanelIsAddedBelowTheLoss) {
  const auto dir = std::filesystem::temp_directory_path() / ("train_units_probe_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::vector<nlohmann::json> recs;
  for (int s = 1; s <= 10; ++s) recs.push_back({{"step", s}, {"loss", 5.0 / s}, {"ce", 1.0 / s}, {"mse", 0.5}});
  plot_loss_curve(recs, (dir / "a.png").string(), 400, 300);
  EXPECT_EQ(cv::imread((dir / "a.png").string()).rows, 300);  // no probes: the loss alone
  recs.push_back({{"step", 5}, {"probe_train_acc", 0.4}, {"probe_heldout_acc", 0.3}});
  recs.push_back({{"step", 10}, {"probe_train_acc", 0.6}, {"probe_heldout_acc", nullptr}});
  plot_loss_curve(recs, (dir / "b.png").string(), 400, 300);
  const cv::Mat img = cv::imread((dir / "b.png").string());
  ASSERT_EQ(img.rows, 300 + 200);
  int coloured = 0;  // the probe curves' pixels in the lower panel
  for (int y = 300; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const auto p = img.at<cv::Vec3b>(y, x);
      coloured += (p[0] != p[1] || p[1] != p[2]);
    }
  EXPECT_GT(coloured, 50);
  std::filesystem::remove_all(dir);
}
