#pragma once
// The trainer behind insightmap-train (docs/training.md): stages vae -> nav -> dagger -> joint on a
// corpus (data/), with the packed sequences built ONLY by tasks::to_context / tasks::to_packed
// (the code the server uses), the objective lambda_CE * CE(length-reweighted) + lambda_map * MSE,
// AdamW with warm-up + cosine decay, gradient clipping and accumulation, checkpoints + exact
// resume, progress/metrics/loss curve, periodic held-out evaluation and MPI data parallelism.
//
// Determinism (what makes --resume and the MPI equivalence exact): every random draw of an
// optimiser step (VAE posterior eps, target noise, flow time) is seeded from (seed, stage, global
// micro-batch index); the data order is the MixtureStream's (its state is checkpointed); the
// micro-batches of a step are formed identically on every rank, and micro-batch j runs on rank
// j mod world. Each micro-batch's loss is scaled by 1 / (accum * world) and the gradients summed
// over ranks, so N ranks with accumulation A equal 1 rank with accumulation N*A up to the order
// of float additions.

#include "insightmap/train/checkpoint.hpp"
#include "insightmap/train/config.hpp"
#include "insightmap/train/mixture.hpp"
#include "insightmap/train/optim.hpp"
#include "insightmap/train/probe.hpp"

#include "insightmap/data/shard.hpp"
#include "insightmap/model/bagel.hpp"
#include "insightmap/model/tokenizer.hpp"
#include "insightmap/model/vae.hpp"
#include "insightmap/tasks/packed_adapter.hpp"

#include <memory>
#include <optional>
#include <ostream>
#include <string>

namespace insightmap::train {

struct RunOptions {
  std::string resume;       // checkpoint directory to continue from ("" = fresh run)
  long max_steps = -1;      // bounded mode: stop after this many optimiser steps in this invocation
                            // (a checkpoint is written there), counted over all stages
  bool progress = true;     // progress bar on stderr (rank 0)
  int progress_tty = -1;    // -1: redraw with '\r' iff stderr is a terminal; 0: plain lines every
                            // log_every steps; 1: always redraw
};

struct StepStats {
  double loss = 0, ce = 0, mse = 0, grad_norm = 0;
  double tokens = 0, examples = 0, ce_tokens = 0, mse_tokens = 0;
  double seconds = 0;
};

struct EvalResult {
  int nav = 0, qa = 0, ground = 0;              // examples evaluated per group
  double nav_action_acc = 0, qa_em = 0, ground_acc25 = 0;
  nlohmann::json to_json() const;
};

class Trainer {
 public:
  Trainer(TrainConfig config, std::ostream& log, RunOptions options = {});
  ~Trainer();
  // Runs the remaining stages; returns the final (or last written) checkpoint directory.
  std::string run();

  const model::Bagel& model() const { return *model_; }
  const model::Vae& vae() const { return *vae_; }
  const model::Tokenizer& tokenizer() const { return *tok_; }
  const TrainState& state() const { return state_; }
  // The item an example index of the corpus turns into for training: decoded, ablation applied
  // (blank map), laid out by data::to_context (map targets dropped when map_loss is off).
  tasks::Context context_of(const data::Example& ex) const;
  EvalResult evaluate(int count);
  // The navigation probes' states (corpus indices, select_probe_states over the training split and
  // the held-out split, eval.nav_probe_states each) and one probe over a list of them: greedy
  // decoding through the serving path, exact macro-action match, per class and confusion matrix.
  const std::vector<std::size_t>& probe_train_states() const { return probe_train_; }
  const std::vector<std::size_t>& probe_heldout_states() const { return probe_heldout_; }
  NavProbeScore probe(const std::vector<std::size_t>& states);

 private:
  void prepare_corpus();
  void prepare_model();
  void run_vae_stage();
  void run_train_stage(const std::string& stage, int steps);
  void run_dagger_stage();
  StepStats train_step(MixtureStream& stream, int stage_id, int stage_step, int total_steps, AdamW& opt);
  void evaluate_and_log(const std::string& stage, class ProgressBar& bar);
  void closed_loop_eval(const std::string& stage, const std::string& checkpoint);
  std::string decode_answer(const tasks::Context& c, int max_new_tokens) const;
  void write_checkpoint(const std::string& name, const AdamW* opt);
  std::string checkpoint_dir(const std::string& name) const;
  data::Example load_item(const ItemRef& r) const;
  nlohmann::json config_fingerprint() const;
  bool stop_requested() const;
  bool progress_tty() const;

  TrainConfig cfg_;
  std::ostream& log_;
  RunOptions opt_;
  std::unique_ptr<data::Dataset> corpus_, dagger_;
  std::unique_ptr<model::Tokenizer> tok_;
  std::unique_ptr<model::Bagel> model_;
  std::unique_ptr<model::Vae> vae_;
  model::BagelConfig bagel_cfg_;
  tasks::TaskConfig task_cfg_;
  TrainState state_;
  // The forward/backward state of a micro-step, reused by every micro-step: its activation arena is
  // planned once for the token budget. (A fresh one per micro-step re-allocated and zero-filled
  // the whole arena each time: 42 % of a training step went to memset and page faults.)
  model::TrainState step_state_;
  std::optional<LoadedCheckpoint> resumed_;
  long steps_this_run_ = 0;
  std::string last_checkpoint_;
  std::vector<std::size_t> heldout_;
  std::vector<std::size_t> probe_train_, probe_heldout_;
  // The nav stage's AdamW state (t, moments) while the joint stage is to continue it
  // (joint.continue_optimizer): from the stage's end in this run, or from a stage-nav / stage-dagger
  // checkpoint that carries it (trainer_state extra "carry_optimizer_step").
  struct OptimCarry {
    int t = 0;
    std::vector<float> m, v;
  };
  std::optional<OptimCarry> carry_;
  std::unique_ptr<class MetricsLog> metrics_;
};

// loss.length_reweight = "split": divides the CE weight of every loss text split's tokens by their
// count, so each split's tokens share its segment weight (1 unless the layout sets one). `b` must
// be tasks::to_packed(contexts, in, model::CeWeighting::Mean). Throws std::logic_error when the
// splits of `contexts` do not account for every CE token of `b`.
void share_ce_weight_per_split(model::PackedBatch& b, const std::vector<const tasks::Context*>& contexts,
                               const tasks::ModelInputs& in);

// DAgger (paper Sec. 5): rolls `policy` out on the training scenes of `cfg.dagger`, and wherever
// its macro-action differs from the expert's from the same state, records the example relabelled
// with the expert's action (and the map after the expert's action). The policy's action is then
// executed (the expert's with probability beta). Writes a corpus directory `out_dir` and returns
// how many examples it holds. Deterministic in cfg.dagger.seed.
struct DaggerReport {
  // successes: episodes ended by the POLICY's STOP within the goal radius (not the expert's STOP
  // executed under beta, not passing through the goal)
  int episodes = 0, steps = 0, errors = 0, successes = 0;
  std::size_t examples = 0;
};
DaggerReport run_dagger(const TrainConfig& cfg, const model::Bagel& policy, const model::Vae& vae,
                        const model::Tokenizer& tok, const tasks::TaskConfig& task, const std::string& out_dir,
                        std::ostream& log);

}  // namespace insightmap::train
