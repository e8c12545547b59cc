#pragma once
// VLN-CE low-level actions and the shortest-path expert.

#include "insightmap/spatial/navgrid.hpp"

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

namespace insightmap::spatial {

// VLN-CE action space (ids as in VLN-CE/Habitat).
enum class Action : int { stop = 0, move_forward = 1, turn_left = 2, turn_right = 3 };
const char* action_name(Action a);           // "STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT"
Action parse_action(const std::string& name); // accepts those names or "0".."3"; throws otherwise

// Two experts share one class:
// * `sight` (the default, "learnable"): aims at the farthest point of the geodesic path in line of
//   sight within `lookahead` (2.5 m); turns only when the heading is off by more than `dead_band`
//   (15 deg), or by more than half a turn while the next forward step would clip an obstacle; near
//   a turn-around (|error| > 180 deg - one turn) always turns left, so the direction never hangs
//   on the sign of a near-180 deg error; stops once within `stop_distance` (1.5 m geodesic, inside
//   R2R's 3 m success radius) with the goal in view: in line of sight and within `face_tolerance`
//   (30 deg) of the heading, turning to face it first where needed. Its labels are a function of
//   what the agent sees far more often than the legacy expert's (docs/spatial-sim.md, "Experts").
// * `legacy`: the expert of the first corpora: heading to the path point 0.6 m ahead, a turn
//   whenever it is off by more than half a turn (7.5 deg), STOP at <= 0.5 m geodesic whatever is
//   in view. Kept selectable for comparison and for corpora built with it.
enum class ExpertKind { sight, legacy };
const char* expert_kind_name(ExpertKind k);           // "sight", "legacy"
ExpertKind parse_expert_kind(const std::string& name); // throws naming the valid choices

struct ExpertConfig {
  ExpertKind kind = ExpertKind::sight;
  float forward_step = 0.25f;                // metres, as the simulator
  float turn_angle = 15.0f * 3.14159265f / 180.0f;  // radians, as the simulator
  float stop_distance = 1.5f;                // stop once geodesic distance <= min(this, goal radius)
  float lookahead = 2.5f;                    // metres of path ahead the aim point is taken from
  float dead_band = 15.0f * 3.14159265f / 180.0f;       // sight: heading error tolerated, radians
  float face_tolerance = 30.0f * 3.14159265f / 180.0f;  // sight: goal this close to the heading is in view
  // sight: once the aim point is nearer than this (a corner reached), aim at the path's next
  // line-of-sight point beyond it, so a corner is one decisive turn instead of an arc of single
  // steps while the view round it opens.
  float arrive_distance = 0.5f;
  // sight: the path it follows keeps clear of obstacles (NavGrid::steering_field): cells nearer
  // than clearance_ref to one cost up to 1 + clearance_weight times their length.
  float clearance_ref = 0.5f;    // metres
  float clearance_weight = 4.0f;
  // The legacy expert's settings (kind legacy, stop 0.5 m, lookahead 0.6 m, no dead band).
  static ExpertConfig legacy();
  void validate() const;
};

// Follows the geodesic gradient towards one goal. Keeps the goal's distance field.
class ShortestPathExpert {
 public:
  // `look_at_xy` (world) is what must be in view at STOP for the sight expert, e.g. the goal
  // object's centre; empty = the goal point itself.
  ShortestPathExpert(const NavGrid& grid, const Eigen::Vector2f& goal_xy, float goal_radius,
                     const ExpertConfig& config = {},
                     std::optional<Eigen::Vector2f> look_at_xy = std::nullopt);
  // Next action for an agent at position_xy (world) facing yaw (radians). STOP when the geodesic
  // distance to the goal is within the stop distance (sight: and the goal is in view), or if the
  // agent stands somewhere with no path to the goal. A pure function of the state, so DAgger can
  // relabel any state the policy visits.
  Action next_action(const Eigen::Vector2f& position_xy, float yaw) const;
  // Sight expert: true if look_at is in line of sight (over navigable cells to the goal point)
  // and within face_tolerance of `yaw`.
  bool goal_in_view(const Eigen::Vector2f& position_xy, float yaw) const;
  const ExpertConfig& config() const { return config_; }
  // Geodesic distance from position_xy to the goal, metres (kUnreachable if disconnected).
  float distance_to_goal(const Eigen::Vector2f& position_xy) const;
  float stop_distance() const { return stop_; }
  const std::vector<float>& field() const { return field_; }

 private:
  // World direction to follow from p (unit xy), from the path `lookahead` ahead; zero if none.
  Eigen::Vector2f desired_direction(const Eigen::Vector2f& p) const;
  struct Sighted {
    Eigen::Vector2f point;
    Eigen::Vector2i cell;
    bool goal = false;
  };
  // Walks the field downhill from cell c for up to `lookahead` metres; the farthest path point in
  // line of sight from `from` (string pulling). nullopt where c has no path to the goal.
  std::optional<Sighted> farthest_in_sight(const Eigen::Vector2f& from, Eigen::Vector2i c) const;
  Eigen::Vector2f sight_direction(const Eigen::Vector2f& p) const;
  Action next_action_legacy(const Eigen::Vector2f& p, float yaw) const;
  Action next_action_sight(const Eigen::Vector2f& p, float yaw) const;
  const NavGrid* grid_;
  Eigen::Vector2f goal_;
  Eigen::Vector2f look_at_;
  ExpertConfig config_;
  float stop_ = 0.5f;
  std::vector<float> field_;  // metres from every cell to the goal
  std::vector<float> steer_;  // sight: steering field (NavGrid::steering_field), followed downhill
};

}  // namespace insightmap::spatial
