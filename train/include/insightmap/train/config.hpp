#pragma once
// TrainConfig: everything insightmap-train reads from configs/train/*.json (docs/training.md lists
// every key). from_json starts from the defaults below, rejects unknown keys (naming them and the
// section) and validates; to_json writes every key back, so a checkpoint records the exact config
// it was trained with and --resume can refuse a mismatched one.
//
// Stages (paper Sec. 5, run in this order, a stage with 0 steps/episodes is skipped):
//   0 vae     pretrain the VAE on corpus maps and views (reconstruction + beta KL), then freeze it
//   1 nav     navigation-only training (mixture C0)
//   2 dagger  roll the policy out in the simulator, relabel with the expert where it errs, aggregate
//   3 joint   the full mixture (C1..C4 per `ablation.mixture`, DAgger data in the navigation share)
//
// Ablation switches (paper Tables 2-4):
//   ablation.gen_branch  "trainable" | "frozen"        A1 frozen / A2, A3 trainable
//   loss.map_loss        true | false                  A2 off / A3 on
//   task.map_variant     "blank" | "unnumbered" | "full" B1 / B2 / B3
//   ablation.mixture     "C0" .. "C4"                  which tasks the joint stage draws

#include "insightmap/data/corpus.hpp"
#include "insightmap/tasks/config.hpp"
#include "insightmap/tasks/context.hpp"

#include <nlohmann/json.hpp>

#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>

namespace insightmap::train {

struct TrainConfigError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct OptimConfig {
  float lr = 3e-4f;             // peak learning rate
  float beta1 = 0.9f;
  float beta2 = 0.95f;
  float eps = 1e-8f;
  float weight_decay = 0.0f;
  bool decay_1d = false;        // weight decay on 1-D tensors (biases, norms)
  int warmup_steps = 20;        // linear 0 -> lr over these optimiser steps
  float min_lr_ratio = 0.1f;    // cosine decays lr to lr * min_lr_ratio at the stage's last step
  float grad_clip = 1.0f;       // global L2 norm; <= 0 disables
};

struct BatchConfig {
  int accum = 2;                // micro-steps per optimiser step (over all ranks: accum * world)
  int token_budget = 1024;      // tokens per micro-step; examples are packed greedily up to it
  int max_examples = 16;        // per micro-step, at most
};

struct LossSettings {
  float lambda_ce = 3.0f;       // paper default
  float lambda_map = 1.0f;      // paper default
  bool map_loss = true;         // false: target maps are dropped from the contexts (A2)
  // CE token weights of the loss text splits (the CE term is sum(w ce) / sum(w) over a micro-batch):
  //   "sqrt"  (JSON true too; the default) BAGEL's ce_loss_reweighting: 1/sqrt(n) per token of a
  //           split with n label tokens, so a split weighs sqrt(n): a 2-token "stop" answer weighs
  //           sqrt(2) against sqrt(7) for a move answer
  //   "split" every answer split's tokens share a total weight of 1 (1/n each): every decision
  //           (stop included) counts the same, whatever its length
  //   "none"  (JSON false too) every token weighs 1: the plain mean
  std::string length_reweight = "sqrt";
};

struct VaeStageConfig {
  int steps = 200;              // optimiser steps (0: skip; then `vae_init` must name an ae.safetensors)
  int batch = 4;                // images per step
  float lr = 1e-3f;
  float beta = 1e-4f;           // KL weight
  int images = 512;             // distinct corpus images sampled for the pretraining pool
  int groups = 32;              // GroupNorm groups (BAGEL: 32; the checkpoint loader assumes 32)
};

struct StageSteps {
  int steps = 0;                // optimiser steps of the stage (0: skip)
};

// The joint stage: its steps and how its optimiser starts.
struct JointStage : StageSteps {
  // true: continue the navigation stage's AdamW (moments and step count t) instead of a fresh one,
  // so the mixture switch does not re-estimate the moments from zero at a high learning rate.
  bool continue_optimizer = false;
  float lr = -1.0f;             // peak learning rate of the stage; -1: optim.lr
  int warmup_steps = -1;        // linear warm-up of the stage; -1: optim.warmup_steps
  float peak_lr(const OptimConfig& o) const { return lr < 0 ? o.lr : lr; }
  int warmup(const OptimConfig& o) const { return warmup_steps < 0 ? o.warmup_steps : warmup_steps; }
};

// Measurements of the periodic / stage-end evaluation (they never change what is trained, so
// --resume ignores this section).
struct EvalSettings {
  // Navigation probes: this many navigation states of the training split and as many held-out
  // (validation scenes), spread over episodes (select_probe_states), decoded greedily through the
  // serving path; exact macro-action accuracy, per-class recall, confusion matrix. 0: no probes.
  int nav_probe_states = 8;
  // Closed loop at the end of the nav and joint stages: this many val_unseen episodes run by
  // eval::run_harness (SR, SPL, OS, NE, collisions per episode). 0: off.
  int closed_loop_episodes = 0;
  int closed_loop_scenes = 4;       // val_unseen scenes they are spread over
  int closed_loop_max_steps = 500;  // low-level step limit per episode (VLN-CE's 500)
  std::uint64_t closed_loop_seed = 7;  // the benchmark stream (insightmap-eval's --seed)
};

struct DaggerConfig {
  int episodes = 0;             // policy rollouts (0: skip the stage)
  int max_steps = 40;           // macro-actions per rollout
  float beta = 0.0f;            // probability that the expert's action is executed instead
  std::uint64_t scene_first = 0, scene_last = 0;  // training scenes rolled out in
  std::uint64_t seed = 7;
  // Which rollout states are recorded, relabelled with the expert: "errors" (where the policy's
  // action differs from the expert's: the shipped recipe) or "all" (every visited state).
  std::string record = "errors";
  // Share of the joint stage's navigation draws taken from the DAgger states, the rest from the
  // corpus' expert episodes. < 0 (default, the shipped recipe): the states join the navigation
  // pool, each as likely as a corpus example, so with many states they outnumber the expert's own.
  double share = -1.0;
};

struct AblationConfig {
  bool gen_frozen = false;      // "frozen": every *_moe_gen tensor, vae2llm, llm2vae, time embedder
  std::string mixture = "C4";   // C0 .. C4
  // Task weights of the joint stage; derived from `mixture` unless given explicitly.
  std::map<std::string, double> weights;  // {"nav", "qa", "sqa", "ground"} -> weight
};

struct CorpusSection {
  std::string dir;              // corpus directory (manifest.json + shards)
  bool build_if_missing = true; // build it with data::build_corpus from `build` when absent
  data::CorpusConfig build;     // seed, scenes, examples, mixture of the corpus
};

struct TrainConfig {
  std::string model_config;     // configs/model/*.json (vocab and special ids filled from the tokenizer)
  std::string init;             // optional checkpoint dir whose weights start the run
  std::string vae_init;         // optional ae.safetensors (skips nothing; stage vae trains from it)
  // Function-preserving depth growth of `init`'s model before training (model/grow.hpp); 0 keeps
  // the depth. Applied once, when the run starts from `init` (a resumed run has the grown model).
  struct Grow {
    int llm_layers = 0;
    int vit_layers = 0;
  } grow;
  std::string output = "out/train";
  std::uint64_t seed = 1;
  int tokenizer_vocab = 1024;   // BPE trained on the corpus text when the run starts from scratch
  CorpusSection corpus;
  tasks::TaskConfig task;
  OptimConfig optim;
  BatchConfig batch;
  LossSettings loss;
  VaeStageConfig vae;
  StageSteps nav;
  JointStage joint;
  DaggerConfig dagger;
  AblationConfig ablation;
  EvalSettings eval;
  int checkpoint_every = 100;   // optimiser steps; a checkpoint is also written at every stage end
  int keep_checkpoints = 2;     // older step checkpoints are deleted
  int eval_every = 100;         // optimiser steps (0: only at stage ends)
  int eval_examples = 24;       // held-out examples decoded per evaluation
  int log_every = 1;
  int threads = 1;              // OpenMP threads (1 is fastest on a loaded 2-core box)

  void validate() const;  // throws TrainConfigError naming the field and value
  static TrainConfig from_json(const nlohmann::json& j, const std::string& base_dir = "");
  static TrainConfig load(const std::string& path);  // relative paths resolve against the CWD
  nlohmann::json to_json() const;
};

// Task weights of a mixture name: C0 nav; C1 nav (+ DAgger); C2 + ground; C3 + qa, sqa; C4 all
// (nav 0.65, the static share split qa 0.45 : sqa 0.25 : ground 0.30 as the corpus). Throws
// TrainConfigError naming the value and the choices.
std::map<std::string, double> mixture_weights(const std::string& name);
bool mixture_uses_dagger(const std::string& name);

// The keys (dotted paths) whose values differ between two configs, for a mismatch message.
std::string config_diff(const nlohmann::json& a, const nlohmann::json& b);

}  // namespace insightmap::train
