#pragma once
// NavMemory: the spatial memory of ONE navigation episode or robot session, and the inputs of
// each policy step built from it exactly as the corpus builder builds training examples
// (data/src/navigation.cpp replay_navigation; docs/eval-harness.md). One instance per session,
// no globals; not thread-safe (one thread drives one session).
//
// Macro states. State 0 is the start; state k+1 is the state after the k-th macro-action. The
// caller calls observe() once per macro state (never for STOP, which does not move), and
// add_position() for EVERY low-level state (start included) as the agent moves, so the
// trajectory is the low-level path as in the corpus.
//
// At macro state t (= num_states() - 1) input() returns, as the corpus does:
//   H_t  = tasks::sample_history(t): earlier states' RGB resized to view_px (INTER_AREA; kept as is
//          when already that size), labels 1..n, the camera position and yaw of each state;
//   o_t  = the state's RGB as observed (not resized);
//   m_t  = the local map (heading up, map_style.local_extent_m) of the TSDF holding o_0..o_t, the
//          trajectory so far, the agent at state t and the markers of map_spec(H_t, variant),
//          drawn through tasks::render_navigation_map.
// Frames: world z up, metres, yaw radians about +z from +x; T_world_cam per spatial/camera.hpp.

#include "insightmap/tasks/history.hpp"
#include "insightmap/tasks/layout.hpp"

#include "insightmap/spatial/camera.hpp"
#include "insightmap/spatial/map_render.hpp"
#include "insightmap/spatial/simulator.hpp"
#include "insightmap/spatial/tsdf.hpp"

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace insightmap::tasks {

struct NavMemoryConfig {
  int view_px = 64;                   // history view side (data::NavConfig::view_px)
  spatial::MapStyle map_style;        // local map style (data::nav_map_style)
  spatial::TsdfConfig tsdf;           // fusion settings (data::corpus_tsdf_config)
  HistorySamplerConfig history;       // max views and recency gamma (data::NavConfig)
  MapVariant map_variant = MapVariant::full;  // must equal TaskConfig::map_variant
  // Throws std::invalid_argument naming the bad field and value.
  void validate() const;
};

class NavMemory {
 public:
  explicit NavMemory(const NavMemoryConfig& config);
  NavMemory(NavMemory&&) noexcept;
  NavMemory& operator=(NavMemory&&) noexcept;
  ~NavMemory();

  // Forgets everything (new episode / session, the goal included) and starts an empty TSDF.
  void reset();

  // The episode's goal (world metres), for the diagnostic map variant goal only: render_map() and
  // input() then draw it, as data::replay_navigation does. Only the evaluation harness knows it; a
  // server never sets it, so a goal-variant memory without one throws at render_map().
  void set_goal(const std::optional<Eigen::Vector3f>& goal_world) { goal_ = goal_world; }
  const std::optional<Eigen::Vector3f>& goal() const { return goal_; }

  // One macro state's observation: rgb CV_8UC3 (RGB order), depth CV_32FC1 metres (0 = none) of
  // the same size, the camera intrinsics and pose, and the agent's floor state. Fuses the frame
  // into the TSDF. Throws std::invalid_argument on an empty or mistyped image.
  void observe(const cv::Mat& rgb, const cv::Mat& depth, const spatial::Intrinsics& intrinsics,
               const Eigen::Isometry3f& T_world_cam, const spatial::AgentState& agent);
  // Renders the frame at the agent's camera with `sim`'s renderer and intrinsics (camera height
  // from sim.config()) and observes it, as the corpus replay does.
  void observe_in(const spatial::Simulator& sim, const spatial::AgentState& agent);

  // Appends a low-level agent position (world metres) to the trajectory drawn on the map.
  void add_position(const Eigen::Vector3f& position_world);

  int num_states() const { return static_cast<int>(states_.size()); }
  int current_state() const { return num_states() - 1; }
  const std::vector<Eigen::Vector2f>& trajectory_xy() const { return trajectory_; }
  const std::vector<spatial::AgentState>& states() const { return states_; }
  const std::vector<Eigen::Isometry3f>& poses() const { return poses_; }
  const spatial::Tsdf& tsdf() const;
  // The latest observed frame at full size (o_t; empty before the first observe()).
  const cv::Mat& current_frame() const { return current_; }
  // Bytes of image data the memory holds: every past state only at the history view size
  // (view_px², what H_t can show), the current frame at full size (o_t), so a long session does
  // not keep every full-resolution frame.
  std::size_t image_bytes() const;

  // H_t at the current state (see the top of this file). Throws std::logic_error before the first
  // observe().
  std::vector<LabelledView> history() const;
  // m for the current agent state, trajectory and TSDF, with the markers of `spec`. With the spec of
  // step t after the state t+1 was observed this is the corpus' m_{t+1}. Variant goal: a spec
  // without goal_world takes set_goal()'s; with neither it throws std::invalid_argument.
  MapImage render_map(const MapSpec& spec) const;
  // The full navigation input of the current state (instruction q, H_t, o_t, m_t).
  NavigationInput input(const std::string& instruction) const;

  const NavMemoryConfig& config() const { return config_; }

 private:
  NavMemoryConfig config_;
  std::unique_ptr<spatial::Tsdf> tsdf_;
  std::vector<cv::Mat> views_;  // each state's frame at view_px (the history view's pixels)
  cv::Mat current_;             // the latest frame at full size
  std::vector<spatial::AgentState> states_;
  std::vector<Eigen::Isometry3f> poses_;
  std::vector<Eigen::Vector2f> trajectory_;
  std::optional<Eigen::Vector3f> goal_;
};

}  // namespace insightmap::tasks
