#pragma once
// Task prompts and context layout (paper Sec. 3.1-3.4): the ONE function per task that turns a
// task's inputs (and, for training, its targets) into a Context. The corpus builder, the trainer
// and the server all call these; docs/tasks.md writes the templates down.
//
// Labels. Every view carries a location label: an integer >= 1, strictly increasing in the order
// the views are given (history: temporal order; static tasks: selection order). The prompt writes
// "Location <label>:" before the view and the map renderer draws <label> at the view's camera
// position (MapSpec below is what to hand it). Grounding's f is such a label.
//
// Layout per task (T = text segment, V = ViT image, E = clean VAE image, N = noised VAE target):
//   navigation  T(instruction) | {T(Location l:) V E?}* T(Current observation:) V E?
//               T(Map:) V? E? T(question) || T(action)* N(m_{t+1})*
//   qa          T(scene intro) {T(Location l:) V E?}* T(Scene map:) V? E? | T(question) || T(answer)*
//   situated_qa same prefix | T(situation + question) || T(answer)*
//   grounding   same prefix | T(description + format hint) || T(box)* N(m*)*
// "|" = prefix_end, "||" = target_begin, * = with loss. E only if TaskConfig::vae_views,
// V?/E? of the map per vit_map / vae_map.

#include "insightmap/tasks/actions.hpp"
#include "insightmap/tasks/config.hpp"
#include "insightmap/tasks/context.hpp"
#include "insightmap/tasks/grounding.hpp"

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace insightmap::tasks {

struct LabelledView {
  cv::Mat rgb;     // CV_8UC3 RGB, any size (resized to the configured size)
  int label = 0;   // >= 1
  Eigen::Vector3f position_world = Eigen::Vector3f::Zero();  // camera / agent position, metres
  float yaw = 0.0f;                                          // radians about world +z
};

// What the map renderer must draw for a context: the variant and the numbered locations.
struct MapMarker {
  int label = 0;
  Eigen::Vector3f position_world = Eigen::Vector3f::Zero();
  float yaw = 0.0f;
};
struct MapSpec {
  MapVariant variant = MapVariant::full;
  // One per view, in view order. The renderer draws them as numbered dots (full), as dots
  // without numbers (unnumbered) or not at all (blank).
  std::vector<MapMarker> markers;
  // Variant goal only: the episode's goal (world), drawn as a disc on navigation maps. Required
  // for a goal navigation map (render_navigation_map throws without it); ignored otherwise.
  std::optional<Eigen::Vector3f> goal_world;
};
// The spec for these views: one marker per view with its label and position.
MapSpec map_spec(const std::vector<LabelledView>& views, MapVariant variant);
// The numbers a map drawn from `spec` shows: the markers' labels for full and goal, none otherwise.
std::vector<int> drawn_labels(const MapSpec& spec);

// A rendered map and what it was drawn with.
struct MapImage {
  cv::Mat rgb;                    // CV_8UC3 RGB
  MapVariant variant = MapVariant::full;
  std::vector<int> drawn_labels;  // numbers the renderer drew (== drawn_labels(spec))
};

struct NavigationInput {
  std::string instruction;            // q
  std::vector<LabelledView> history;  // H_t, temporal order (see history.hpp), <= max_history_views
  cv::Mat current;                    // o_t, CV_8UC3 RGB
  MapImage map;                       // m_t, drawn with map_spec(history, config.map_variant)
};
struct NavigationTarget {
  MacroAction action;  // a_t
  cv::Mat next_map;    // m_{t+1}, CV_8UC3 RGB (resized to map_vae)
};

struct SceneInput {
  std::vector<LabelledView> views;  // selected views, selection order
  MapImage map;                     // full-scene map, drawn with map_spec(views, variant)
};
struct QaInput {
  SceneInput scene;
  std::string question;
};
struct SituatedQaInput {
  SceneInput scene;
  std::string situation;  // position and facing, e.g. "I am standing by the sink, facing the door."
  std::string question;
};
struct GroundingInput {
  SceneInput scene;
  std::string description;  // referring expression
};
struct GroundingTarget {
  CameraBox box;     // frame = label of the first view that sees the object
  cv::Mat target_map;  // m*: the input map with the target box drawn
};

// Each throws std::invalid_argument naming the bad value: empty text, text containing a special
// token spelling ("<|"...), an empty or non-CV_8UC3 image, a label < 1 or not increasing, more
// views than the TaskConfig limit ("navigation history has 12 views; TaskConfig::max_history_views
// is 10"), a map whose variant differs from config.map_variant or whose drawn labels differ from
// the views' labels, a grounding frame that is not a view label. The config is validated first.
Context layout_navigation(const NavigationInput& in, const std::optional<NavigationTarget>& target,
                          const TaskConfig& config);
Context layout_qa(const QaInput& in, const std::optional<std::string>& answer, const TaskConfig& config);
Context layout_situated_qa(const SituatedQaInput& in, const std::optional<std::string>& answer,
                           const TaskConfig& config);
Context layout_grounding(const GroundingInput& in, const std::optional<GroundingTarget>& target,
                         const TaskConfig& config);

// Model output of a QA / situated-QA request -> answer text: surrounding whitespace, quotes and a
// trailing "<|im_end|>" removed, nothing else changed (eval normalises for its metrics). Never
// throws; may return "" (the server answers that as an empty answer).
std::string answer_from_output(std::string_view text);

// The fixed prompt strings (docs/tasks.md quotes them), exposed so tests and the contact sheet
// do not duplicate them.
namespace prompts {
inline constexpr const char* kInstruction = "Instruction: ";
inline constexpr const char* kLocation = "Location ";  // + label + ":"
inline constexpr const char* kCurrent = "Current observation:";
inline constexpr const char* kMap = "Map:";
inline constexpr const char* kNavQuestion =
    "What is the next action? Answer with move forward N cm, turn left N degrees, turn right N "
    "degrees or stop.";
inline constexpr const char* kSceneIntro =
    "Views of a scene; each is labelled with the location number drawn on the scene map.";
inline constexpr const char* kSceneMap = "Scene map:";
inline constexpr const char* kQuestion = "Question: ";
inline constexpr const char* kSituation = "Situation: ";
inline constexpr const char* kAnswerHint = " Answer briefly.";
inline constexpr const char* kGround = "Find the object: ";
inline constexpr const char* kGroundHint =
    " Answer with [f, cx, cy, cz, sx, sy, sz]: f is the first location that shows it, the box centre "
    "and size in metres in that view's camera frame (x right, y down, z forward).";
}  // namespace prompts

}  // namespace insightmap::tasks
