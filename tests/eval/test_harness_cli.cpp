// insightmap-eval end to end: a randomly initialised tiny checkpoint (made here with the model
// library's save) plus every non-model baseline on a small val_unseen split; then insightmap-ablate
// on the same checkpoint. Asserts the report files exist and parse, the metric names match the
// fixtures, and the expert (upper bound) succeeds and beats random.
#include "insightmap/eval/score_io.hpp"

#include "insightmap/model/bagel.hpp"
#include "insightmap/model/tokenizer.hpp"
#include "insightmap/model/vae.hpp"
#include "insightmap/tasks/config.hpp"
#include "insightmap/tasks/layout.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

namespace fs = std::filesystem;
namespace im = insightmap::model;
namespace it = insightmap::tasks;
using nlohmann::json;

namespace {

const std::string kData = INSIGHTMAP_TEST_DATA;
const std::string kBin = INSIGHTMAP_BIN_DIR;

// A tiny random checkpoint: the bagel-tiny config (ViT grid <= 4x4, latent grid <= 8x8), random
// weights, a random VAE and a 300-token BPE whose last four ids are the config's special tokens.
void make_tiny_checkpoint(const fs::path& dir) {
  const im::BagelConfig cfg = im::BagelConfig::load(kData + "/bagel-tiny/config.json");
  im::Bagel b(cfg);
  b.init_random(3);
  b.save(dir.string());
  im::Vae vae(cfg.vae);
  vae.init_random(4);
  vae.save((dir / "ae.safetensors").string());
  im::BpeTrainerConfig bc;
  bc.vocab_size = 300;
  bc.special_tokens = {"<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>"};
  const std::vector<std::string> texts = {it::prompts::kNavQuestion, it::prompts::kSceneIntro, "Location 1:",
                                          "move forward 75 cm", "turn left 30 degrees", "stop",
                                          "Instruction: walk past the sofa to the kitchen", "Current observation:"};
  im::train_bpe(texts, bc).save((dir / "tokenizer.json").string());
}

// Image sizes that fit the tiny model's position tables.
void write_task_config(const fs::path& path) {
  it::TaskConfig c;
  c.current_vit = c.history_vit = c.scene_vit = {28, 28};
  c.map_vit = {56, 56};
  c.current_vae = c.history_vae = c.scene_vae = {16, 16};
  c.map_vae = {32, 32};
  std::ofstream(path) << it::task_config_to_json(c).dump(1);
}

int run(const std::string& cmd) {
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

std::vector<json> read_jsonl(const fs::path& p) {
  std::ifstream in(p);
  std::vector<json> out;
  std::string line;
  while (std::getline(in, line)) out.push_back(json::parse(line));
  return out;
}

}  // namespace

TEST(EvalCli, TinyCheckpointAndBaselinesOnSmallSplit) {
  const fs::path root = fs::temp_directory_path() / ("im_eval_cli_" + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root / "ckpt");
  make_tiny_checkpoint(root / "ckpt");
  write_task_config(root / "task.json");
  const fs::path out = root / "report";
  const std::string cmd = kBin + "/insightmap-eval --checkpoint " + (root / "ckpt").string() + " --task-config " +
                          (root / "task.json").string() + " --split val_unseen --scenes 2 --episodes 6 --questions 4" +
                          " --baselines random,forward,expert,blind,mfa,random-box --mfa-scenes 1 --figures 1" +
                          " --threads 2 --out " + out.string() + " > " + (root / "stdout.md").string();
  ASSERT_EQ(run(cmd), 0) << cmd;

  for (const char* f : {"metrics.json", "report.md", "episodes.jsonl", "questions.jsonl", "grounding.jsonl",
                        "figures/nav_r2r_sr_spl.png"})
    EXPECT_TRUE(fs::is_regular_file(out / f)) << f;
  const json m = insightmap::eval::read_json_file((out / "metrics.json").string());
  const std::string split = "val_unseen";
  const json nav_fx = insightmap::eval::read_json_file(kData + "/metrics/nav_expected.json")["mean"];
  for (const char* p : {"model", "blind", "random", "forward", "expert"}) {
    ASSERT_TRUE(m["nav_all"][split].contains(p)) << p;
    for (auto k = nav_fx.begin(); k != nav_fx.end(); ++k)
      EXPECT_TRUE(m["nav_all"][split][p].contains(k.key())) << p << " " << k.key();
  }
  const double sr_expert = m["nav_all"][split]["expert"]["SR"].get<double>();
  const double sr_random = m["nav_all"][split]["random"]["SR"].get<double>();
  EXPECT_GE(sr_expert, 0.9);
  EXPECT_GT(sr_expert, sr_random);
  EXPECT_EQ(m["nav_all"][split]["expert"]["count"].get<int>(), 6);
  const json qa_fx = insightmap::eval::read_json_file(kData + "/metrics/qa_expected.json")["leo"];
  for (const char* p : {"model", "mfa"})
    for (auto k = qa_fx.begin(); k != qa_fx.end(); ++k)
      if (k.key() != "per_item") {
        EXPECT_TRUE(m["qa"][split][p]["leo"].contains(k.key())) << p << " " << k.key();
      }
  for (const char* p : {"model", "mfa"}) EXPECT_TRUE(m["sqa"][split][p]["leo"].contains("EM")) << p;
  for (const char* p : {"model", "random-box"}) {
    EXPECT_TRUE(m["ground"][split][p]["raw"].contains("Acc@0.25")) << p;
    EXPECT_TRUE(m["ground"][split][p]["refined"].contains("Acc@0.5")) << p;
  }
  // Records: one line per (policy, episode) and per (policy, question).
  const auto eps = read_jsonl(out / "episodes.jsonl");
  EXPECT_GE(eps.size(), 5u * 6u - 2u);  // blind skips a scene with a single episode (none here)
  for (const auto& e : eps)
    if (e["policy"] == "blind") {
      EXPECT_NE(e["instruction_from"], e["episode_id"]);
    }
  EXPECT_FALSE(read_jsonl(out / "questions.jsonl").empty());
  EXPECT_FALSE(read_jsonl(out / "grounding.jsonl").empty());
  int figures = 0;
  for (const auto& f : fs::directory_iterator(out / "figures"))
    if (f.path().filename().string().rfind("trajectory_", 0) == 0) {
      ++figures;
      EXPECT_FALSE(cv::imread(f.path().string()).empty()) << f.path();
    }
  EXPECT_GE(figures, 5);  // one per navigation policy
  std::ifstream md(out / "report.md");
  const std::string report((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
  EXPECT_NE(report.find("Table IV"), std::string::npos);

  // The ablation runner on the same checkpoint under two names.
  const fs::path ab = root / "ablate";
  const std::string acmd = kBin + "/insightmap-ablate --checkpoints A1=" + (root / "ckpt").string() +
                           ",C4=" + (root / "ckpt").string() + " --task-config " + (root / "task.json").string() +
                           " --scenes 1 --episodes 2 --out " + ab.string() + " > /dev/null";
  ASSERT_EQ(run(acmd), 0) << acmd;
  const json tables = insightmap::eval::read_json_file((ab / "ablation.json").string());
  EXPECT_EQ(tables["tables"]["A"].size(), 1u);
  EXPECT_EQ(tables["tables"]["C"].size(), 1u);
  EXPECT_TRUE(fs::is_regular_file(ab / "ablation.md"));
  EXPECT_TRUE(fs::is_regular_file(ab / "A1" / "metrics.json"));
  // --reuse takes the earlier per-checkpoint report instead of evaluating again: same tables;
  // a report made for another checkpoint directory is refused.
  const std::string rlog = (root / "reuse.log").string();
  ASSERT_EQ(run(kBin + "/insightmap-ablate --reuse --checkpoints A1=" + (root / "ckpt").string() + ",C4=" +
                (root / "ckpt").string() + " --task-config " + (root / "task.json").string() +
                " --scenes 1 --episodes 2 --out " + ab.string() + " > /dev/null 2> " + rlog),
            0);
  std::ifstream rl(rlog);
  const std::string reuse_log((std::istreambuf_iterator<char>(rl)), std::istreambuf_iterator<char>());
  EXPECT_NE(reuse_log.find("reusing"), std::string::npos) << reuse_log;
  EXPECT_EQ(insightmap::eval::read_json_file((ab / "ablation.json").string()), tables);
  fs::copy(root / "ckpt", root / "ckpt2", fs::copy_options::recursive);
  EXPECT_NE(run(kBin + "/insightmap-ablate --reuse --checkpoints A1=" + (root / "ckpt2").string() + " --task-config " +
                (root / "task.json").string() + " --scenes 1 --episodes 2 --out " + ab.string() + " > /dev/null 2>&1"),
            0);

  // Bad input: a one-line reason and a non-zero exit.
  EXPECT_NE(run(kBin + "/insightmap-eval --out " + (root / "x").string() + " --baselines oracle 2> /dev/null"), 0);
  EXPECT_NE(run(kBin + "/insightmap-eval --out " + (root / "x").string() + " --baselines blind 2> /dev/null"), 0);
  fs::remove_all(root);
}
