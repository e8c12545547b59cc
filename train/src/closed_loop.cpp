// The trainer's measurements beside the training loss: the periodic / stage-end evaluation
// (held-out decoding, the navigation probes) and the closed-loop run at the end of a stage.
#include "insightmap/train/progress.hpp"
#include "insightmap/train/trainer.hpp"

#include "insightmap/eval/harness.hpp"

#include <chrono>
#include <cmath>
#include <iomanip>
#include <sstream>

namespace insightmap::train {
using nlohmann::json;

namespace {
double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}
json recall_or_null(const NavProbeScore& s, std::size_t c) {
  const double r = s.recall(c);
  return std::isnan(r) ? json(nullptr) : json(r);
}
std::string percent(const json& v) {
  if (!v.is_number()) return "-";
  std::ostringstream os;
  os << std::fixed << std::setprecision(1) << 100.0 * v.get<double>() << "%";
  return os.str();
}
}  // namespace

void Trainer::evaluate_and_log(const std::string& stage, ProgressBar& bar) {
  if (!heldout_.empty() && cfg_.eval_examples > 0) {
    const auto t0 = std::chrono::steady_clock::now();
    EvalResult e = evaluate(cfg_.eval_examples);
    json rec = e.to_json();
    rec["stage"] = stage;
    rec["step"] = state_.global_step;
    rec["eval_seconds"] = seconds_since(t0);
    metrics_->write(rec);
  }
  if (cfg_.eval.nav_probe_states == 0 || (probe_train_.empty() && probe_heldout_.empty())) return;
  const auto t0 = std::chrono::steady_clock::now();
  json rec{{"stage", stage}, {"step", state_.global_step}};
  std::string line = "[" + stage + "] probe at step " + std::to_string(state_.global_step) + ":";
  for (const auto& [name, states] : {std::pair<const char*, const std::vector<std::size_t>*>{"train", &probe_train_},
                                     {"heldout", &probe_heldout_}}) {
    if (states->empty()) continue;
    const NavProbeScore s = probe(*states);
    const std::string key = std::string("probe_") + name;
    rec[key] = s.to_json();
    rec[key + "_acc"] = s.accuracy();
    rec[key + "_stop_recall"] = recall_or_null(s, 0);  // class 0 is stop (macro_classes)
    line += std::string(" ") + (name == std::string("train") ? "train" : "held-out") + " " +
            percent(s.accuracy()) + " of " + std::to_string(s.count) + " (stop recall " +
            percent(rec[key + "_stop_recall"]) + " of " + std::to_string(s.support(0)) + ");";
  }
  rec["probe_seconds"] = seconds_since(t0);
  metrics_->write(rec);
  std::ostringstream sec;
  sec << std::fixed << std::setprecision(1) << rec["probe_seconds"].get<double>();
  bar.finish();
  log_ << line << " " << sec.str() << " s\n" << std::flush;
}

void Trainer::closed_loop_eval(const std::string& stage, const std::string& checkpoint) {
  const auto t0 = std::chrono::steady_clock::now();
  // The stage's checkpoint loaded as insightmap-eval loads one, with the corpus' settings applied,
  // so the closed-loop inputs are drawn as the training inputs were.
  const eval::LoadedModel m(checkpoint);
  eval::HarnessConfig hc;
  hc.split = "val_unseen";
  hc.scenes = cfg_.eval.closed_loop_scenes;
  hc.episodes = cfg_.eval.closed_loop_episodes;
  hc.tasks = {tasks::TaskKind::navigation};
  hc.seed = cfg_.eval.closed_loop_seed;
  hc.max_low_steps = cfg_.eval.closed_loop_max_steps;
  hc.threads = 1;
  hc.figure_episodes = 0;
  eval::apply_checkpoint_settings(m, hc);
  const eval::HarnessResult r = eval::run_harness(hc, &m);
  double sr = 0, spl = 0, os = 0, ne = 0, coll = 0;
  int n = 0;
  for (const auto& ep : r.episodes) {
    if (ep.policy != "model") continue;
    metrics_->write({{"stage", stage}, {"step", state_.global_step}, {"closed_loop_episode", ep.episode_id},
                     {"scene_id", ep.scene_id}, {"style", ep.style}, {"SR", ep.metrics.sr}, {"SPL", ep.metrics.spl},
                     {"OS", ep.metrics.os}, {"NE", ep.metrics.ne}, {"collisions", ep.collisions},
                     {"macro_steps", ep.macro_steps}, {"parse_failures", ep.parse_failures}});
    sr += ep.metrics.sr, spl += ep.metrics.spl, os += ep.metrics.os, ne += ep.metrics.ne, coll += ep.collisions;
    ++n;
  }
  const double k = std::max(1, n);
  const double sec = seconds_since(t0);
  metrics_->write({{"stage", stage}, {"step", state_.global_step}, {"closed_loop_episodes", n},
                   {"closed_loop_split", "val_unseen"}, {"closed_loop_scene_seeds", r.scene_seeds},
                   {"closed_loop_sr", sr / k}, {"closed_loop_spl", spl / k}, {"closed_loop_os", os / k},
                   {"closed_loop_ne", ne / k}, {"closed_loop_collisions", coll / k}, {"closed_loop_seconds", sec}});
  log_ << "[" << stage << "] closed loop on " << n << " val_unseen episodes: SR " << std::fixed << std::setprecision(1)
       << 100 * sr / k << "% SPL " << 100 * spl / k << " OS " << 100 * os / k << "% NE " << std::setprecision(2)
       << ne / k << " m, " << std::setprecision(1) << coll / k << " collisions/episode, " << sec << " s\n"
       << std::flush;
}

}  // namespace insightmap::train
