// The trainer end to end on a synthetic corpus with a micro model: every stage runs, checkpoints
// are servable model directories, an interrupted + resumed run ends bit-identical to an
// uninterrupted one (same data order, optimiser state and random draws), and a corrupt or
// mismatched checkpoint is refused with a message naming the problem.
#include "synthetic.hpp"

#include "insightmap/data/corpus.hpp"
#include "insightmap/model/bagel.hpp"
#include "insightmap/train/trainer.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

using namespace insightmap;
using namespace insightmap::train;
namespace fs = std::filesystem;

namespace {

struct TempDir {
  fs::path path;
  explicit TempDir(const std::string& tag = "run") {
    path = fs::temp_directory_path() / ("train_resume_" + tag + "_" + std::to_string(::getpid()));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

const std::string& corpus_dir() {
  static TempDir* dir = new TempDir("corpus");  // one corpus for every test of this binary
  static const std::string c = [] {
    const std::string p = (dir->path / "corpus").string();
    fixtures::write_synthetic_corpus(p, 48);
    return p;
  }();
  return c;
}

TrainConfig config(const std::string& out) {
  return TrainConfig::from_json(fixtures::micro_train_config(corpus_dir(), out));
}

std::vector<float> params_of(const std::string& ckpt) { return model::Bagel::load(ckpt).params.values(); }

std::string run_error(const TrainConfig& c, const RunOptions& o) {
  std::ostringstream log;
  try {
    Trainer t(c, log, o);
    t.run();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(TrainerResume, InterruptedRunEndsBitIdenticalToUninterrupted) {
  TempDir tmp;
  std::ostringstream log;
  RunOptions quiet;
  quiet.progress = false;
  // Uninterrupted: vae (2 steps) + nav (3) + joint (3).
  const auto full_cfg = config((tmp.path / "full").string());
  Trainer full(full_cfg, log, quiet);
  const std::string full_end = full.run();
  EXPECT_EQ(fs::path(full_end).filename(), "final");
  for (const char* f : {"config.json", "model.safetensors", "ae.safetensors", "tokenizer.json", "task.json",
                        "corpus.json", "trainer_state.json"})
    EXPECT_TRUE(fs::exists(tmp.path / "full" / "final" / f)) << f;
  {
    // The servable model carries the settings its corpus was built with, as the manifest has them.
    std::ifstream man(full_cfg.corpus.dir + "/manifest.json");
    const nlohmann::json manifest = nlohmann::json::parse(man);
    EXPECT_EQ(data::read_checkpoint_corpus((tmp.path / "full" / "final").string()), manifest.at("config"));
  }
  EXPECT_TRUE(fs::exists(tmp.path / "full" / "loss.png"));
  // metrics: one record per optimiser step of nav and joint
  std::ifstream m(tmp.path / "full" / "metrics.jsonl");
  int loss_records = 0;
  for (std::string line; std::getline(m, line);) loss_records += nlohmann::json::parse(line).contains("loss");
  EXPECT_EQ(loss_records, 6);

  // Interrupted twice: after 2 optimiser steps (inside nav) and after 2 more (inside joint).
  auto part_cfg = config((tmp.path / "part").string());
  RunOptions o = quiet;
  o.max_steps = 2;
  { Trainer t(part_cfg, log, o); t.run(); }
  const std::string ck1 = latest_checkpoint(part_cfg.output);
  ASSERT_FALSE(ck1.empty());
  o.resume = ck1;
  { Trainer t(part_cfg, log, o); t.run(); }
  const std::string ck2 = latest_checkpoint(part_cfg.output);
  ASSERT_NE(ck1, ck2);
  o.resume = ck2;
  o.max_steps = -1;
  Trainer rest(part_cfg, log, o);
  const std::string part_end = rest.run();

  const auto a = params_of(full_end), b = params_of(part_end);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(a, b) << "resumed training diverged";
  // and training moved the weights at all
  const auto init = params_of((tmp.path / "full" / "checkpoints" / "stage-vae").string());
  EXPECT_NE(init, a);
  // the resumed metrics log reads as one run
  std::ifstream pm(tmp.path / "part" / "metrics.jsonl");
  std::vector<long> steps;
  for (std::string line; std::getline(pm, line);) {
    const auto j = nlohmann::json::parse(line);
    if (j.contains("loss")) steps.push_back(j.at("step").get<long>());
  }
  EXPECT_EQ(steps, (std::vector<long>{1, 2, 3, 4, 5, 6}));
}

TEST(TrainerResume, CorruptOrMismatchedCheckpointIsRefused) {
  TempDir tmp;
  std::ostringstream log;
  RunOptions o;
  o.progress = false;
  o.max_steps = 2;
  const auto cfg = config((tmp.path / "run").string());
  { Trainer t(cfg, log, o); t.run(); }
  const std::string ck = latest_checkpoint(cfg.output);
  ASSERT_FALSE(ck.empty());

  // A different learning rate: refused, naming the key.
  auto other = fixtures::micro_train_config(corpus_dir(), cfg.output);
  other["optim"]["lr"] = 5e-4;
  RunOptions r = o;
  r.resume = ck;
  const std::string mismatch = run_error(TrainConfig::from_json(other), r);
  EXPECT_NE(mismatch.find("different config"), std::string::npos) << mismatch;
  EXPECT_NE(mismatch.find("optim.lr"), std::string::npos) << mismatch;

  // One flipped byte in the weights: refused, naming the file.
  const fs::path weights = fs::path(ck) / "model.safetensors";
  auto flip = [&] {
    std::fstream f(weights, std::ios::in | std::ios::out | std::ios::binary);
    const auto at = static_cast<std::streamoff>(fs::file_size(weights) - 5);
    f.seekg(at);
    char c = 0;
    f.read(&c, 1);
    f.seekp(at);
    c = static_cast<char>(c ^ 0x5a);
    f.write(&c, 1);
  };
  flip();
  const std::string corrupt = run_error(cfg, r);
  EXPECT_NE(corrupt.find("model.safetensors fails its checksum"), std::string::npos) << corrupt;

  flip();  // restored
  // A truncated optimiser file: refused, naming it.
  fs::resize_file(fs::path(ck) / "optimizer.safetensors", 10);
  EXPECT_NE(run_error(cfg, r).find("optimizer.safetensors"), std::string::npos);

  // Not a checkpoint at all.
  RunOptions bad = o;
  bad.resume = (tmp.path / "nowhere").string();
  EXPECT_NE(run_error(cfg, bad).find("is not a directory"), std::string::npos);
}

TEST(TrainerAblations, SwitchesChangeWhatIsTrained) {
  TempDir tmp;
  std::ostringstream log;
  RunOptions o;
  o.progress = false;
  // A1: the generation branch is frozen, so its weights end where they started.
  auto j = fixtures::micro_train_config(corpus_dir(), (tmp.path / "a1").string());
  j["ablation"] = {{"gen_branch", "frozen"}};
  Trainer a1(TrainConfig::from_json(j), log, o);
  const auto start = a1.model().params.values();
  const std::string end = a1.run();
  const auto m = model::Bagel::load(end);
  int gen = 0, und_moved = 0;
  for (int id = 0; id < m.params.size(); ++id) {
    const auto& info = m.params.info(id);
    const bool moved = !std::equal(m.params.value(id), m.params.value(id) + info.size, start.begin() + info.offset);
    if (info.name.find("_moe_gen") != std::string::npos || info.name.rfind("llm2vae.", 0) == 0) {
      ++gen;
      EXPECT_FALSE(moved) << info.name;
    } else if (info.name.find("q_proj.weight") != std::string::npos) {
      und_moved += moved;
    }
  }
  EXPECT_GT(gen, 0);
  EXPECT_GT(und_moved, 0);
  // A2: without map loss there are no target maps in the contexts; B1: the map input is blank.
  auto k = fixtures::micro_train_config(corpus_dir(), (tmp.path / "b1").string());
  k["loss"] = {{"map_loss", false}};
  k["task"]["map_variant"] = "blank";
  k["vae"]["steps"] = 0;
  Trainer b1(TrainConfig::from_json(k), log, o);
  const auto ctx = b1.context_of(fixtures::synthetic_example(0, false));
  ASSERT_EQ(ctx.task, tasks::TaskKind::navigation);
  for (const auto& s : ctx.segments) {
    EXPECT_NE(s.role, tasks::SegmentRole::target_map);
    if (s.role == tasks::SegmentRole::map) {
      EXPECT_EQ(cv::countNonZero(s.image.reshape(1) != 255), 0);
    }
  }
  // evaluation runs the serving path on held-out examples and reports per task group
  const EvalResult e = b1.evaluate(2);  // eval_examples = 2 held-out examples
  EXPECT_EQ(e.nav + e.qa + e.ground, 2);
  EXPECT_GE(e.nav_action_acc, 0.0);
  EXPECT_LE(e.nav_action_acc, 1.0);
}
