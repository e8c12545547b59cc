#pragma once
// Label audit of a navigation corpus (issue 17): are the expert's labels a function of what the
// model sees? Reads only example metadata (no images), so it runs on any corpus in seconds.
//
// Macro labels are "type x steps" (0 stop, 1 forward, 2 left, 3 right; steps 1..max). Measures:
// * mix: count of every macro label;
// * single-step share: moves and turns (not STOP) that are one low-level step;
// * turn reversals: turns whose direction differs from the episode's previous turn (any number of
//   forward moves between them), and immediate ones (a turn right after the opposite turn);
// * goal in view at STOP: share of episodes whose STOP state's view shows the goal object
//   (meta goal_pixel_share > 0, written by the corpus replay; -1 when the corpus predates it);
// * label entropy in nats: H(a), H(a | previous macro), H(a | previous two), with the accuracy a
//   predictor that knows only that context can reach (sum over contexts of the largest count / N).

#include "insightmap/data/shard.hpp"

#include <nlohmann/json.hpp>

#include <map>
#include <string>
#include <vector>

namespace insightmap::data {

struct LabelAudit {
  std::size_t episodes = 0, macros = 0;
  std::map<std::string, std::size_t> mix;          // "1x3" -> count
  double stop_share = 0.0;                          // STOP labels / all labels
  double single_step_share = 0.0;                   // of non-STOP labels
  double turn_reversal_share = 0.0;                 // of turns, vs the episode's previous turn
  double immediate_reversal_share = 0.0;            // of turns, vs the label just before
  double goal_visible_at_stop = -1.0;               // of episodes; -1 = not recorded by this corpus
  double entropy = 0.0, entropy_given_prev = 0.0, entropy_given_prev2 = 0.0;  // nats
  double majority_acc = 0.0, prev_acc_cap = 0.0, prev2_acc_cap = 0.0;         // [0, 1]
  double turn_deg_per_episode = 0.0, forward_m_per_episode = 0.0;

  nlohmann::json to_json() const;
  // The learnable-label gates of issue 17: reversals < 10 %, single-step macros < 25 %, goal in
  // view at STOP > 90 %. Returns the failed gates as readable lines (empty = all pass).
  std::vector<std::string> failed_gates() const;
};

// Audits the navigation examples of `ds` (any split). turn_step_deg / forward_step_m convert steps
// into degrees and metres.
LabelAudit audit_labels(const Dataset& ds, double turn_step_deg = 15.0, double forward_step_m = 0.25);

}  // namespace insightmap::data
