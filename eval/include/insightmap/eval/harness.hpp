#pragma once
// The benchmark harness behind insightmap-eval (docs/eval-harness.md): generates the embedded
// benchmark of a split (procedural scenes, navigation episodes with R2R- and RxR-style
// instructions, QA / situated QA / grounding questions, all with data/'s generators), runs a
// checkpoint in-process and the baselines over it, and scores everything with eval/'s metrics.
//
// Navigation is closed loop: the policy's macro-action is executed in the simulator low-level
// step by step (collisions as the simulator resolves them), and a model sees inputs built by
// tasks::NavMemory with the corpus' settings (memory_config_for), i.e. exactly the inputs
// data::replay_navigation trains on. Positions for the metrics are the simulator's low-level
// states in the world frame (z up, metres); every measure used is rotation invariant, so the
// Habitat y-up convention of nav.hpp does not change a number. Geodesic distances come from the
// navigation grid (spatial/navgrid.hpp) towards the episode goal.

#include "insightmap/eval/ground.hpp"
#include "insightmap/eval/nav.hpp"
#include "insightmap/eval/qa.hpp"

#include "insightmap/data/example.hpp"
#include "insightmap/data/navigation.hpp"
#include "insightmap/data/static_tasks.hpp"
#include "insightmap/model/bagel.hpp"
#include "insightmap/model/tokenizer.hpp"
#include "insightmap/model/vae.hpp"
#include "insightmap/spatial/scene.hpp"
#include "insightmap/spatial/simulator.hpp"
#include "insightmap/tasks/nav_memory.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/core/mat.hpp>

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace insightmap::eval {

// Policy names. Navigation: model, blind (the model with another episode's instruction of the
// same scene), random, forward (forward until blocked), expert (shortest path, the upper bound).
// QA / situated QA: model, mfa (most frequent answer of the train scenes). Grounding: model,
// random-box (the box of a random object of the named object's category).
inline constexpr const char* kBaselineNames = "random, forward, expert, blind, mfa, random-box";
bool is_model_policy(const std::string& name);  // "model" or "blind"

struct HarnessConfig {
  std::string split = "val_unseen";         // train | val_seen | val_unseen (ignored with scene_seeds)
  std::vector<std::uint64_t> scene_seeds;   // explicit scenes (--scene-seeds); empty: from split
  int scenes = 4;                           // scenes of the split when scene_seeds is empty
  int episodes = 24;                        // navigation episodes, spread over the scenes
  int questions = 24;                       // questions per static task, spread over the scenes
  std::set<tasks::TaskKind> tasks = {tasks::TaskKind::navigation, tasks::TaskKind::qa,
                                     tasks::TaskKind::situated_qa, tasks::TaskKind::grounding};
  std::vector<std::string> baselines;       // subset of kBaselineNames; "model" runs with a checkpoint
  std::uint64_t seed = 7;                   // benchmark stream (episodes, questions, random policies)
  int max_low_steps = 500;                  // VLN-CE's episode step limit (simulator max_steps)
  int threads = 1;                          // scenes evaluated in parallel
  int figure_episodes = 2;                  // Fig.-4 figures per navigation policy
  int mfa_scenes = 2;                       // train scenes whose answers give the MFA baseline
  int decode_tokens = 24;                   // max new tokens per navigation reply (answers: 32, boxes: 64)
  // A corpus directory: navigation episodes are that corpus' own (its episodes on each scene,
  // rebuilt from the examples' metadata, the trajectory replayed in the simulator) instead of
  // freshly drawn ones, e.g. to measure closed-loop SR on the training episodes themselves.
  std::string episodes_from;
  data::NavConfig nav;                      // corpus navigation settings (TSDF, map, history)
  data::StaticConfig statics;               // corpus static-task settings
  std::string split_label() const;          // split, or "seeds_A-B" for explicit scenes
  // Throws std::invalid_argument naming the bad field, value and the valid choices.
  void validate() const;
};

// "A-B" (inclusive, A <= B) or "A" -> the seeds; throws naming the text.
std::vector<std::uint64_t> parse_scene_seeds(const std::string& text);
// "nav,qa,sqa,ground" -> kinds; throws naming an unknown task and the known ones.
std::set<tasks::TaskKind> parse_task_list(const std::string& text);
// Comma list of baseline names, validated against kBaselineNames.
std::vector<std::string> parse_baseline_list(const std::string& text);

// NavMemory settings of a corpus NavConfig (data::nav_map_style, data::corpus_tsdf_config, the
// history sampler of max_history_views / history_gamma, view_px, map_variant): one source of the
// shared settings, so training examples and closed-loop inputs cannot drift apart.
tasks::NavMemoryConfig memory_config_for(const data::NavConfig& nav);

// A checkpoint directory loaded for evaluation: config.json + model.safetensors (Bagel::load),
// tokenizer.json, ae.safetensors. The TaskConfig is, in order: `task_config_path` (TaskConfig
// JSON), the checkpoint's task.json, trainer_state.json's train_config.task, the defaults; then
// task_config_for_model() (the order insightmapd uses).
struct LoadedModel {
  LoadedModel(const std::string& dir, const std::string& task_config_path = "");
  std::string dir;
  model::Bagel bagel;
  model::Tokenizer tokenizer;
  model::Vae vae;
  tasks::TaskConfig task;
  nlohmann::json train_config;  // trainer_state.json's train_config, or null
  nlohmann::json train_state;   // the whole trainer_state.json, or null
  nlohmann::json corpus;        // corpus.json: the training corpus' CorpusConfig::to_json(), or null
};

// Takes the corpus settings a checkpoint was trained on (its corpus.json, data::apply_corpus_settings)
// into `config.nav` / `config.statics`, and the map variant of `task` into both, so the evaluated
// inputs are drawn as the training inputs were. Absent keys keep the defaults. Returns the keys applied.
std::vector<std::string> apply_checkpoint_settings(const LoadedModel& model, HarnessConfig& config);

// One generated scene of the benchmark.
struct BenchScene {
  std::uint64_t seed = 0;
  std::string split;  // split of the scene itself (spatial::split_of_seed, or the requested one)
  std::shared_ptr<spatial::Scene> scene;
  std::shared_ptr<spatial::Simulator> sim;  // render = false; observations via its renderer
  std::vector<data::NavEpisode> episodes;
  std::vector<data::Example> qa, sqa, ground;
};
// Generates scene `seed` and its share of episodes / questions (deterministic in config.seed,
// the seed and the split label). Throws std::runtime_error naming the scene on failure.
BenchScene make_bench_scene(std::uint64_t seed, int episodes, int questions, const HarnessConfig& config);

// What a navigation policy sees at one macro step.
struct NavStepInput {
  const BenchScene* scene = nullptr;
  const data::NavEpisode* episode = nullptr;
  const std::string* instruction = nullptr;  // what the policy is told (swapped for blind)
  int macro_step = 0;
  bool last_collided = false;                // the previous low-level move was blocked
  const tasks::NavigationInput* nav = nullptr;  // set when the policy needs_memory()
};
struct NavDecision {
  tasks::MacroAction action;
  std::string text;           // the macro-action text (model: its raw reply)
  bool parse_ok = true;
  std::string parse_note;     // parser's note / reason
  double ms = 0.0;
  int context_tokens = 0;
};
class NavPolicy {
 public:
  virtual ~NavPolicy() = default;
  virtual std::string name() const = 0;
  virtual bool needs_memory() const { return false; }
  virtual void begin_episode(const BenchScene& scene, const data::NavEpisode& episode, std::uint64_t seed) = 0;
  virtual NavDecision act(const NavStepInput& in) = 0;
};

// One macro step as recorded (images only when frames are recorded, for figures).
struct StepRecord {
  int step = 0;
  NavDecision decision;
  bool collided = false;
  spatial::AgentState before, after;
  cv::Mat map, current;                        // m_t and o_t
  std::vector<cv::Mat> history;                // H_t views, temporal order
  std::vector<int> history_labels;
};
struct EpisodeRecord {
  std::string policy, episode_id, scene_id, style;  // style "r2r" | "rxr"
  std::string instruction, instruction_from;        // instruction_from: the episode it came from
  NavEpisode trace;                                 // the metric input (positions, geodesics, ...)
  NavMetrics metrics;
  int macro_steps = 0, collisions = 0, parse_failures = 0;
  double policy_ms = 0.0;
  std::vector<StepRecord> steps;
};

// Called at every macro step with the memory's input before the policy acts (tests use it).
using StepObserver = std::function<void(int step, const tasks::NavigationInput& input)>;

// Runs one closed-loop episode (see the top of this file). record_frames keeps images per step.
EpisodeRecord run_nav_episode(const BenchScene& scene, const data::NavEpisode& episode, const std::string& instruction,
                              NavPolicy& policy, const HarnessConfig& config, bool record_frames,
                              std::uint64_t seed, const StepObserver& observer = nullptr);

struct QuestionRecord {
  std::string policy, task, id, scene_id, question, prediction, type;
  std::vector<std::string> answers;
  double ms = 0.0;
};
struct GroundRecord {
  std::string policy, id, scene_id, description, prediction;
  bool parse_ok = false;
  std::string parse_reason;
  GroundItem item;  // pred / gt / proposals in the camera frame of the ground-truth view
  GroundItemResult result;
  double ms = 0.0;
};

// Everything one harness run produced.
struct HarnessResult {
  HarnessConfig config;
  std::string checkpoint;  // "" without a model
  std::vector<std::uint64_t> scene_seeds;
  std::vector<EpisodeRecord> episodes;        // every policy, scene order then episode order
  std::vector<QuestionRecord> questions;      // qa and sqa
  std::vector<GroundRecord> grounding;
  nlohmann::json metrics;                     // the metrics.json object (report.hpp writes it)
  double seconds = 0.0;
};

// Runs every requested policy (and the model when `model` is given) over the benchmark and
// computes the metrics. Throws std::invalid_argument when a policy needs a model and none is
// given. progress (may be null) receives one line per finished scene.
HarnessResult run_harness(const HarnessConfig& config, const LoadedModel* model,
                          const std::function<void(const std::string&)>& progress = nullptr);

// metrics.json object of a result: {"meta": {...}, "nav_r2r" | "nav_rxr" | "nav_all": {split:
// {policy: {NE, OS, SR, SPL, nDTW, nDTW_exact, SDTW, TL, steps, ONE, count, collisions,
// parse_failures}}}, "qa": {split: {policy: {"leo": {BLEU-1.., ROUGE-L, CIDEr, METEOR, EM, EM-R,
// EM-first-match, count}, "raw": {...}}}}, "sqa": {split: {policy: {"leo": {EM, EM-R,
// EM-first-match, count}, "raw": {...}}}}, "ground": {split: {policy: {"raw": {Acc@0.25, Acc@0.5},
// "refined": {...}, "count", "parse_failures"}}}} — metric names as tests/data/metrics/.
// `meteor` may be null (one is loaded when QA answers are scored).
nlohmann::json compute_metrics(const HarnessResult& r, const MeteorScorer* meteor = nullptr);

}  // namespace insightmap::eval
