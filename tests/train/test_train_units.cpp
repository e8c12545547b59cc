// Unit tests of train/: config parsing and validation, the lr schedule, the optimiser's state
// restore, the mixture stream (deterministic, weights, resumable) and the
// loss-curve figure.
#include "insightmap/train/config.hpp"
#include "insightmap/train/mixture.hpp"
#include "insightmap/train/optim.hpp"
#include "insightmap/train/progress.hpp"

#include "insightmap/model/adamw.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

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
