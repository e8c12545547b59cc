#pragma once
// Navigation probes of the trainer's evaluation (docs/training.md, "Feedback"): a TRAIN probe and
// a HELD-OUT probe of N navigation states each, spread over many episodes, decoded greedily
// through the serving path and scored by exact macro-action match, per class (recall) and as a
// confusion matrix. The selection and the scoring are pure functions, so tests can check them on
// a known case; Trainer::probe() runs the model.

#include "insightmap/tasks/actions.hpp"

#include <nlohmann/json.hpp>

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

namespace insightmap::train {

// A navigation example of the corpus as a probe candidate: its index, its episode and its macro
// step in that episode (examples without an episode id count as an episode of their own).
struct ProbeCandidate {
  std::size_t index = 0;
  std::string episode;
  int step = 0;
};

// Up to `count` candidates' indices spread over as many episodes as possible: with E episodes each
// gives at most ceil(count / E) states, evenly spaced over its steps (state floor((j + 0.5) L / k)
// of its L states for j < k); taken round by round (every episode's first pick, then every
// episode's second, ...) in episode order of first appearance. Deterministic; the result is
// shorter than `count` only when the episodes hold fewer than ceil(count / E) states each.
std::vector<std::size_t> select_probe_states(const std::vector<ProbeCandidate>& candidates, int count);

// Every macro-action class of a macro grid, in the order of the confusion matrix: stop, then move
// forward, turn left, turn right at 1..max_steps steps each.
std::vector<tasks::MacroAction> macro_classes(const tasks::MacroConfig& macro);

struct NavProbeScore {
  std::vector<std::string> classes;       // class names (format_macro_action): the rows
  std::vector<std::vector<int>> confusion;  // [expert class][predicted class, then "unparsed"]
  int count = 0, correct = 0;
  double accuracy() const { return count ? static_cast<double>(correct) / count : 0.0; }
  int support(std::size_t c) const;       // states whose expert label is class c
  double recall(std::size_t c) const;     // correct / support of class c; NaN without support
  // {"count", "accuracy", "classes", "columns" (classes + "unparsed"), "confusion", "support":
  //  {class: n}, "recall": {class: r or null}}
  nlohmann::json to_json() const;
};

// Scores predictions (nullopt: the text did not parse) against expert labels of the same states.
// A prediction outside the grid's classes counts as unparsed. Throws std::invalid_argument when
// the two lists differ in length or an expert label is outside the grid (naming it).
NavProbeScore score_nav_probe(const std::vector<tasks::MacroAction>& expert,
                              const std::vector<std::optional<tasks::MacroAction>>& predicted,
                              const tasks::MacroConfig& macro);

}  // namespace insightmap::train
