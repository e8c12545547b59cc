// The recipe and measurement changes of issue 17, end to end on the synthetic corpus and the micro
// model: the "split" CE weighting gives every answer the same total weight, the joint stage can
// continue the nav stage's AdamW at its own learning rate (and --resume across the boundary stays
// bit-identical), and the stage-end evaluation writes the navigation probes to metrics.jsonl.
#include "synthetic.hpp"

#include "insightmap/model/bagel.hpp"
#include "insightmap/model/safetensors.hpp"
#include "insightmap/train/optim.hpp"
#include "insightmap/train/trainer.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

using namespace insightmap;
using namespace insightmap::train;
namespace fs = std::filesystem;

namespace {

struct TempDir {
  fs::path path;
  explicit TempDir(const std::string& tag) {
    path = fs::temp_directory_path() / ("train_recipe_" + tag + "_" + std::to_string(::getpid()));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

const std::string& corpus_dir() {
  static TempDir* dir = new TempDir("corpus");
  static const std::string c = [] {
    const std::string p = (dir->path / "corpus").string();
    fixtures::write_synthetic_corpus(p, 48);
    return p;
  }();
  return c;
}

nlohmann::json base_config(const fs::path& out) {
  auto j = fixtures::micro_train_config(corpus_dir(), out.string());
  j["vae"]["steps"] = 0;  // a random VAE is enough here, and faster
  return j;
}

RunOptions quiet() {
  RunOptions o;
  o.progress = false;
  return o;
}

std::vector<nlohmann::json> metrics_of(const fs::path& out) {
  std::vector<nlohmann::json> r;
  std::ifstream in(out / "metrics.jsonl");
  for (std::string line; std::getline(in, line);) r.push_back(nlohmann::json::parse(line));
  return r;
}

std::vector<float> moment(const fs::path& ckpt, const char* name) {
  return model::SafetensorsFile::open((ckpt / "optimizer.safetensors").string()).f32(name);
}

nlohmann::json state_of(const fs::path& ckpt) {
  std::ifstream in(ckpt / "trainer_state.json");
  return nlohmann::json::parse(in);
}

// Total CE weight of every loss text split of `ctxs` packed with `weighting` (+ "split" sharing).
std::vector<double> split_weights(const Trainer& t, const std::vector<tasks::Context>& ctxs, const std::string& mode) {
  const tasks::ModelInputs in{&t.model().cfg, &t.tokenizer(), &t.vae()};
  std::vector<const tasks::Context*> ptrs;
  for (const auto& c : ctxs) ptrs.push_back(&c);
  model::PackedBatch b = tasks::to_packed(
      ptrs, in, mode == "sqrt" ? model::CeWeighting::LengthReweight : model::CeWeighting::Mean, {});
  if (mode == "split") share_ce_weight_per_split(b, ptrs, in);
  std::vector<double> out;
  std::size_t k = 0;
  for (const auto& c : ctxs) {
    const auto counts = tasks::segment_token_counts(c, in);
    for (std::size_t si = 0; si < c.segments.size(); ++si) {
      if (c.segments[si].kind != tasks::SegmentKind::text || !c.segments[si].loss) continue;
      double w = 0;
      for (int j = 0; j < counts[si] - 1; ++j) w += b.ce_weights.at(k++);
      out.push_back(w);
    }
  }
  EXPECT_EQ(k, b.ce_weights.size());
  return out;
}

}  // namespace

// "stop" is a short answer: under BAGEL's 1/sqrt(n) it weighs sqrt(n_stop) < sqrt(n_move) in total;
// under "split" every answer's tokens share one unit.
TEST(LossWeighting, SplitGivesEveryDecisionTheSameTotalWeight) {
  TempDir tmp("weights");
  auto j = base_config(tmp.path / "out");
  Trainer t(TrainConfig::from_json(j), std::cerr, quiet());
  data::Example stop = fixtures::synthetic_example(0, false), move = fixtures::synthetic_example(1, false);
  ASSERT_EQ(stop.task, tasks::TaskKind::navigation);
  ASSERT_EQ(move.task, tasks::TaskKind::navigation);
  stop.action = {spatial::Action::stop, 1};
  move.action = {spatial::Action::move_forward, 3};
  const std::vector<tasks::Context> ctxs = {t.context_of(stop), t.context_of(move),
                                            t.context_of(fixtures::synthetic_example(2, false))};  // + a QA answer
  const auto sqrt_w = split_weights(t, ctxs, "sqrt");
  const auto split_w = split_weights(t, ctxs, "split");
  const auto mean_w = split_weights(t, ctxs, "none");
  ASSERT_EQ(split_w.size(), 3u);
  for (double w : split_w) EXPECT_NEAR(w, 1.0, 1e-6);
  EXPECT_LT(sqrt_w[0], sqrt_w[1]) << "BAGEL's weighting favours the longer move answer";
  EXPECT_NEAR(sqrt_w[0] * sqrt_w[0], mean_w[0], 1e-4);  // sqrt(n) in total for n tokens
  EXPECT_NEAR(sqrt_w[1] * sqrt_w[1], mean_w[1], 1e-4);
  EXPECT_LT(mean_w[0], mean_w[1]);
  // and a training run with it goes through
  j["loss"] = {{"length_reweight", "split"}};
  j["output"] = (tmp.path / "run").string();
  j["joint"]["steps"] = 0;
  Trainer r(TrainConfig::from_json(j), std::cerr, quiet());
  EXPECT_NO_THROW(r.run());
}

// joint.continue_optimizer: the joint stage starts from the nav stage's moments and step count,
// at joint.lr with its own warm-up. Evidence: AdamW's v after one more step is
// beta2 * v_nav + (1 - beta2) g^2 >= beta2 * v_nav everywhere, which a fresh optimiser
// ((1 - beta2) g^2 alone) violates; and t counts on from the nav stage's.
TEST(JointOptimizer, ContinuesTheNavMomentsAtItsOwnLearningRate) {
  TempDir tmp("joint");
  auto run = [&](const std::string& name, bool carry) {
    auto j = base_config(tmp.path / name);
    j["joint"] = {{"steps", 1}, {"continue_optimizer", carry}, {"lr", 2e-4}, {"warmup_steps", 1}};
    Trainer t(TrainConfig::from_json(j), std::cerr, quiet());
    t.run();
    return tmp.path / name / "checkpoints";
  };
  const fs::path cont = run("cont", true), fresh = run("fresh", false);
  const float beta2 = TrainConfig::from_json(base_config(tmp.path)).optim.beta2;
  auto below = [&](const fs::path& ck) {  // elements where v_joint < beta2 v_nav
    const auto vn = moment(ck / "stage-nav", "exp_avg_sq"), vj = moment(ck / "stage-joint", "exp_avg_sq");
    EXPECT_EQ(vn.size(), vj.size());
    int n = 0;
    for (std::size_t i = 0; i < vn.size(); ++i) n += vj[i] < beta2 * vn[i] * (1 - 1e-5f);
    return n;
  };
  EXPECT_EQ(below(cont), 0);
  EXPECT_GT(below(fresh), 100) << "a fresh optimiser must fail the check (else the test proves nothing)";
  EXPECT_EQ(state_of(cont / "stage-joint").at("optimizer_step"), 3 + 1);  // nav's 3, then 1
  EXPECT_EQ(state_of(fresh / "stage-joint").at("optimizer_step"), 1);
  // The learning rates as configured: nav at optim.* (1e-3, warm-up 2), joint at joint.lr.
  for (const auto& r : metrics_of(tmp.path / "cont")) {
    if (!r.contains("lr")) continue;
    const int s = r.at("stage_step").get<int>() - 1;
    const float want = r.at("stage") == "joint" ? lr_at(s, 1, 2e-4f, 1, 0.1f) : lr_at(s, 3, 1e-3f, 2, 0.1f);
    EXPECT_FLOAT_EQ(r.at("lr").get<float>(), want) << r.dump();
  }
}

// Interrupted exactly at the nav/joint boundary (the stage-nav checkpoint carries the moments the
// joint stage continues) and inside the joint stage: bit-identical to an uninterrupted run.
TEST(JointOptimizer, ResumeAcrossTheBoundaryIsBitIdentical) {
  TempDir tmp("joint_resume");
  auto cfg = [&](const std::string& name) {
    auto j = base_config(tmp.path / name);
    j["joint"] = {{"steps", 3}, {"continue_optimizer", true}, {"lr", 3e-4}, {"warmup_steps", 0}};
    return TrainConfig::from_json(j);
  };
  Trainer full(cfg("full"), std::cerr, quiet());
  const std::string full_end = full.run();

  const TrainConfig part = cfg("part");
  RunOptions o = quiet();
  o.max_steps = 3;  // the whole nav stage: its stage-nav checkpoint is the latest
  { Trainer t(part, std::cerr, o); t.run(); }
  const std::string ck1 = latest_checkpoint(part.output);
  ASSERT_EQ(fs::path(ck1).filename(), "stage-nav");
  EXPECT_EQ(state_of(ck1).at("extra").at("carry_optimizer_step"), 3);
  o.resume = ck1;
  o.max_steps = 1;
  { Trainer t(part, std::cerr, o); t.run(); }
  const std::string ck2 = latest_checkpoint(part.output);
  ASSERT_NE(ck2, ck1);
  EXPECT_FALSE(state_of(ck2).at("extra").contains("carry_optimizer_step"));  // the joint stage has its own
  o.resume = ck2;
  o.max_steps = -1;
  Trainer rest(part, std::cerr, o);
  const std::string part_end = rest.run();
  EXPECT_EQ(model::Bagel::load(full_end).params.values(), model::Bagel::load(part_end).params.values())
      << "resumed training diverged";
}

// The stage-end evaluation writes both probes, with accuracy, per-class recall and confusion
// matrix consistent with each other; the loss figure gains its probe panel.
TEST(NavProbe, StageEndEvaluationRecordsBothProbes) {
  TempDir tmp("probe");
  auto j = base_config(tmp.path / "out");
  j["eval"] = {{"nav_probe_states", 5}};
  j["joint"]["steps"] = 0;
  Trainer t(TrainConfig::from_json(j), std::cerr, quiet());
  // 5 states of the train split from 5 different synthetic episodes (4 examples each)
  ASSERT_EQ(t.probe_train_states().size(), 5u);
  std::set<std::size_t> episodes;
  for (auto i : t.probe_train_states()) episodes.insert(i / 4);
  EXPECT_EQ(episodes.size(), 5u);
  EXPECT_FALSE(t.probe_heldout_states().empty());
  t.run();
  int probes = 0;
  for (const auto& r : metrics_of(tmp.path / "out")) {
    if (!r.contains("probe_train")) continue;
    ++probes;
    EXPECT_EQ(r.at("stage"), "nav");
    EXPECT_TRUE(r.contains("probe_seconds"));
    for (const char* k : {"probe_train", "probe_heldout"}) {
      const auto& p = r.at(k);
      int total = 0, diag = 0;
      const auto& m = p.at("confusion");
      for (std::size_t row = 0; row < m.size(); ++row)
        for (std::size_t col = 0; col < m[row].size(); ++col) {
          total += m[row][col].get<int>();
          if (row == col) diag += m[row][col].get<int>();
        }
      EXPECT_EQ(total, p.at("count").get<int>());
      EXPECT_DOUBLE_EQ(p.at("accuracy").get<double>(), static_cast<double>(diag) / total);
      EXPECT_DOUBLE_EQ(r.at(std::string(k) + "_acc").get<double>(), p.at("accuracy").get<double>());
      EXPECT_TRUE(p.at("recall").contains("stop"));
    }
    EXPECT_EQ(r.at("probe_train").at("count"), 5);
  }
  EXPECT_EQ(probes, 1);  // eval_every = 0: once, at the end of the nav stage
  EXPECT_GT(cv::imread((tmp.path / "out" / "loss.png").string()).rows, 500);  // the probe panel below
}
