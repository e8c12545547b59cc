#pragma once
// Baselines and controls of the harness (docs/eval-harness.md). The non-model ones need no
// checkpoint.
//   random     macro-actions drawn i.i.d. from the expert's macro-action frequencies of the
//              evaluated episodes (VLN-CE's random agent samples the train action distribution)
//   forward    "move forward" by the largest macro step until a move is blocked, then STOP
//   expert     the expert's own macro-actions (data's rollout, grouped as the corpus groups them);
//              if the agent ever leaves that path, the shortest-path expert one step at a time
//   model      NavAgent: layout_navigation -> prefill -> greedy decode -> parse (STOP when the
//              reply does not parse); blind = model with another episode's instruction
//   mfa        QA / situated QA: the most frequent target answer of the train scenes' questions
//   random-box grounding: the box of a uniformly drawn object of the target's category

#include "insightmap/eval/harness.hpp"

#include "insightmap/tasks/nav_agent.hpp"

#include <array>
#include <memory>
#include <random>
#include <string>
#include <vector>

namespace insightmap::eval {

// Frequencies of the 1 + 3 * max_steps macro-actions (stop, forward 1..n, left 1..n, right 1..n)
// over the expert macro-actions of `episodes`; uniform when there are none.
std::vector<double> expert_macro_frequencies(const std::vector<const data::NavEpisode*>& episodes,
                                             const tasks::MacroConfig& macro);
tasks::MacroAction macro_of_index(int index, int max_steps);  // inverse of the order above

std::unique_ptr<NavPolicy> make_random_policy(std::vector<double> frequencies, const tasks::MacroConfig& macro);
std::unique_ptr<NavPolicy> make_forward_policy(const tasks::MacroConfig& macro);
// Follows the episode's recorded plan, then the corpus' expert (nav.expert) from where it left it.
std::unique_ptr<NavPolicy> make_expert_policy(const data::NavConfig& nav);
// `name` is "model" or "blind" (only the label differs; the harness swaps the instruction).
std::unique_ptr<NavPolicy> make_model_policy(const LoadedModel& model, const std::string& name, int decode_tokens);

// Most frequent answers[0] (ties: the lexicographically smallest); "" for no examples.
std::string most_frequent_answer(const std::vector<data::Example>& examples);

// The ground-truth item of a grounding example in the camera frame of its target view (box.frame):
// gt = the example's box, proposals = every scene object's world box in that camera frame.
GroundItem ground_truth_item(const data::Example& ex, const spatial::Scene& scene);
// A predicted camera box (frame = any view label of the example) in the target view's frame:
// unchanged when the frames agree, else through the world box (tasks::camera_box_to_world).
Box3 box_in_target_frame(const tasks::CameraBox& pred, const data::Example& ex);
// random-box: a uniformly drawn object of the target's category (target included), in the
// target view's camera frame.
Box3 random_category_box(const data::Example& ex, const spatial::Scene& scene, std::mt19937_64& rng);

}  // namespace insightmap::eval
