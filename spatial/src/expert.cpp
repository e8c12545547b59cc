#include "insightmap/spatial/expert.hpp"

#include "insightmap/spatial/camera.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace insightmap::spatial {

namespace {
constexpr int kDx[8] = {1, -1, 0, 0, 1, 1, -1, -1};
constexpr int kDy[8] = {0, 0, 1, -1, 1, -1, 1, -1};

// True if every point of the segment a -> b (sampled every half cell) lies on navigable cells.
bool segment_free(const NavGrid& g, const Eigen::Vector2f& a, const Eigen::Vector2f& b) {
  const float len = (b - a).norm();
  const int n = std::max(1, static_cast<int>(std::ceil(len / (0.5f * g.cell_size()))));
  for (int i = 0; i <= n; ++i) {
    if (!g.navigable_at(a + (b - a) * (static_cast<float>(i) / static_cast<float>(n)))) return false;
  }
  return true;
}

// The 8-neighbour of c (index into kDx/kDy) with the lowest field value below `here`, without
// cutting corners; -1 if none is lower.
int downhill_neighbour(const NavGrid& g, const std::vector<float>& field, const Eigen::Vector2i& c, float here) {
  int best = -1;
  float bd = here;
  for (int k = 0; k < 8; ++k) {
    const int x = c.x() + kDx[k], y = c.y() + kDy[k];
    if (!g.navigable(x, y)) continue;
    if (k >= 4 && (!g.navigable(x, c.y()) || !g.navigable(c.x(), y))) continue;
    const float v = field[g.index(x, y)];
    if (v < bd) { bd = v; best = k; }
  }
  return best;
}
}  // namespace

const char* action_name(Action a) {
  switch (a) {
    case Action::stop: return "STOP";
    case Action::move_forward: return "MOVE_FORWARD";
    case Action::turn_left: return "TURN_LEFT";
    case Action::turn_right: return "TURN_RIGHT";
  }
  return "?";
}

Action parse_action(const std::string& s) {
  if (s == "STOP" || s == "0") return Action::stop;
  if (s == "MOVE_FORWARD" || s == "1") return Action::move_forward;
  if (s == "TURN_LEFT" || s == "2") return Action::turn_left;
  if (s == "TURN_RIGHT" || s == "3") return Action::turn_right;
  throw std::invalid_argument("unknown action '" + s + "'; known: STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT (or 0-3)");
}

const char* expert_kind_name(ExpertKind k) { return k == ExpertKind::legacy ? "legacy" : "sight"; }

ExpertKind parse_expert_kind(const std::string& name) {
  if (name == "sight") return ExpertKind::sight;
  if (name == "legacy") return ExpertKind::legacy;
  throw std::invalid_argument("unknown expert kind '" + name + "'; known: sight, legacy");
}

ExpertConfig ExpertConfig::legacy() {
  ExpertConfig c;
  c.kind = ExpertKind::legacy;
  c.stop_distance = 0.5f;
  c.lookahead = 0.6f;
  return c;
}

void ExpertConfig::validate() const {
  if (!(forward_step > 0.0f)) throw std::invalid_argument("expert forward_step " + std::to_string(forward_step) + " must be > 0");
  if (!(turn_angle > 0.0f && turn_angle < 3.2f)) throw std::invalid_argument("expert turn_angle " + std::to_string(turn_angle) + " rad must be in (0, pi]");
  if (!(stop_distance > 0.0f)) throw std::invalid_argument("expert stop_distance " + std::to_string(stop_distance) + " must be > 0");
  if (!(clearance_ref > 0.0f)) throw std::invalid_argument("expert clearance_ref " + std::to_string(clearance_ref) + " m must be > 0");
  if (!(clearance_weight >= 0.0f)) throw std::invalid_argument("expert clearance_weight " + std::to_string(clearance_weight) + " must be >= 0");
  if (!(arrive_distance >= 0.0f)) throw std::invalid_argument("expert arrive_distance " + std::to_string(arrive_distance) + " must be >= 0");
  if (!(lookahead > 0.0f)) throw std::invalid_argument("expert lookahead " + std::to_string(lookahead) + " must be > 0");
  if (!(dead_band >= 0.0f && dead_band < 3.2f)) throw std::invalid_argument("expert dead_band " + std::to_string(dead_band) + " rad must be in [0, pi]");
  // A tolerance under half a turn could leave no heading that counts as facing the goal.
  if (!(face_tolerance >= 0.5f * turn_angle && face_tolerance < 3.2f))
    throw std::invalid_argument("expert face_tolerance " + std::to_string(face_tolerance) + " rad must be in [turn_angle / 2, pi]");
}

ShortestPathExpert::ShortestPathExpert(const NavGrid& grid, const Eigen::Vector2f& goal_xy, float goal_radius,
                                       const ExpertConfig& config, std::optional<Eigen::Vector2f> look_at_xy)
    : grid_(&grid), goal_(goal_xy), look_at_(look_at_xy.value_or(goal_xy)), config_(config) {
  config_.validate();
  if (!(goal_radius > 0.0f)) throw std::invalid_argument("goal radius " + std::to_string(goal_radius) + " must be > 0");
  stop_ = std::min(config_.stop_distance, goal_radius);
  field_ = grid.distance_field(goal_xy);
  if (config_.kind == ExpertKind::sight) steer_ = grid.steering_field(goal_xy, config_.clearance_ref, config_.clearance_weight);
}

float ShortestPathExpert::distance_to_goal(const Eigen::Vector2f& p) const {
  const Eigen::Vector2i c = grid_->cell_of(p);
  if (grid_->navigable(c.x(), c.y())) return grid_->sample(field_, p);
  const auto s = grid_->snap(p);
  if (!s) return kUnreachable;
  const float v = field_[grid_->index(grid_->cell_of(*s).x(), grid_->cell_of(*s).y())];
  return v == kUnreachable ? v : v + (p - *s).norm();
}

Eigen::Vector2f ShortestPathExpert::desired_direction(const Eigen::Vector2f& p) const {
  const NavGrid& g = *grid_;
  Eigen::Vector2i c = g.cell_of(p);
  if (!g.navigable(c.x(), c.y())) {
    const auto s = g.snap(p);
    if (!s) return Eigen::Vector2f::Zero();
    c = g.cell_of(*s);
  }
  if (field_[g.index(c.x(), c.y())] == kUnreachable) return Eigen::Vector2f::Zero();
  // Walk the field downhill for `lookahead` metres; aim at the farthest point in line of sight
  // (string pulling), so the chosen heading never points into an obstacle.
  Eigen::Vector2f target = g.centre_of(c.x(), c.y());
  float walked = 0.0f;
  while (walked < config_.lookahead) {
    const float here = field_[g.index(c.x(), c.y())];
    if (here <= 0.0f) { target = goal_; break; }
    const int best = downhill_neighbour(g, field_, c, here);
    if (best < 0) break;
    c += Eigen::Vector2i(kDx[best], kDy[best]);
    walked += (best < 4 ? 1.0f : 1.41421356f) * g.cell_size();
    const Eigen::Vector2f q = g.centre_of(c.x(), c.y());
    if (!segment_free(g, p, q)) break;
    target = q;
  }
  if (field_[g.index(c.x(), c.y())] <= 0.0f && segment_free(g, p, goal_)) target = goal_;
  Eigen::Vector2f d = target - p;
  const float n = d.norm();
  if (n < 1e-4f) {
    d = goal_ - p;
    return d.norm() < 1e-4f ? Eigen::Vector2f::Zero() : Eigen::Vector2f(d.normalized());
  }
  return d / n;
}

std::optional<ShortestPathExpert::Sighted> ShortestPathExpert::farthest_in_sight(const Eigen::Vector2f& from,
                                                                                Eigen::Vector2i c) const {
  const NavGrid& g = *grid_;
  if (!g.navigable(c.x(), c.y()) || field_[g.index(c.x(), c.y())] == kUnreachable) return std::nullopt;
  Sighted out{g.centre_of(c.x(), c.y()), c, false};
  float walked = 0.0f;
  while (walked < config_.lookahead) {
    const float here = steer_[g.index(c.x(), c.y())];
    if (here <= 0.0f) break;
    const int best = downhill_neighbour(g, steer_, c, here);
    if (best < 0) break;
    c += Eigen::Vector2i(kDx[best], kDy[best]);
    walked += (best < 4 ? 1.0f : 1.41421356f) * g.cell_size();
    const Eigen::Vector2f q = g.centre_of(c.x(), c.y());
    if (!segment_free(g, from, q)) break;
    out.point = q;
    out.cell = c;
  }
  if (field_[g.index(out.cell.x(), out.cell.y())] <= 0.0f && segment_free(g, from, goal_)) {
    out.point = goal_;
    out.goal = true;
  }
  return out;
}

Eigen::Vector2f ShortestPathExpert::sight_direction(const Eigen::Vector2f& p) const {
  const NavGrid& g = *grid_;
  Eigen::Vector2i c = g.cell_of(p);
  if (!g.navigable(c.x(), c.y())) {
    const auto s = g.snap(p);
    if (!s) return Eigen::Vector2f::Zero();
    c = g.cell_of(*s);
  }
  std::optional<Sighted> aim = farthest_in_sight(p, c);
  if (!aim) return Eigen::Vector2f::Zero();
  if (!aim->goal && (aim->point - p).norm() < config_.arrive_distance) {
    // At a corner: look past it, if the first stretch towards that point is free.
    const std::optional<Sighted> next = farthest_in_sight(aim->point, aim->cell);
    if (next && (next->point - p).norm() > 1e-3f) {
      const Eigen::Vector2f d = (next->point - p).normalized();
      const float probe = std::min((next->point - p).norm(), 2.0f * config_.forward_step);
      if (segment_free(g, p, p + probe * d)) aim = next;
    }
  }
  Eigen::Vector2f d = aim->point - p;
  if (d.norm() < 1e-4f) d = goal_ - p;
  return d.norm() < 1e-4f ? Eigen::Vector2f::Zero() : Eigen::Vector2f(d.normalized());
}

Action ShortestPathExpert::next_action(const Eigen::Vector2f& p, float yaw) const {
  return config_.kind == ExpertKind::legacy ? next_action_legacy(p, yaw) : next_action_sight(p, yaw);
}

Action ShortestPathExpert::next_action_legacy(const Eigen::Vector2f& p, float yaw) const {
  const float dist = distance_to_goal(p);
  if (dist == kUnreachable || dist <= stop_) return Action::stop;
  const Eigen::Vector2f d = desired_direction(p);
  if (d.isZero()) return Action::stop;
  const float err = wrap_angle(std::atan2(d.y(), d.x()) - yaw);
  const float half = 0.5f * config_.turn_angle;
  // Within half a turn the heading is as good as turning can make it.
  if (std::abs(err) > half + 1e-4f) return err > 0 ? Action::turn_left : Action::turn_right;
  // A forward move that clips an obstacle is still taken: the simulator slides along it, while
  // turning would only overshoot to the other side of the desired heading.
  return Action::move_forward;
}

bool ShortestPathExpert::goal_in_view(const Eigen::Vector2f& p, float yaw) const {
  const Eigen::Vector2f to = look_at_ - p;
  // Standing on the look-at point: anything is "in view"; no direction to face.
  if (to.norm() < 1e-3f) return true;
  const float err = wrap_angle(std::atan2(to.y(), to.x()) - yaw);
  return std::abs(err) <= config_.face_tolerance + 1e-4f && segment_free(*grid_, p, goal_);
}

Action ShortestPathExpert::next_action_sight(const Eigen::Vector2f& p, float yaw) const {
  const float dist = distance_to_goal(p);
  if (dist == kUnreachable) return Action::stop;
  const float turn = config_.turn_angle;
  // Turn towards a heading error: near a turn-around always left (deterministic), else its sign.
  auto turn_towards = [&](float err) {
    if (std::abs(err) > 3.14159265f - turn + 1e-4f) return Action::turn_left;
    return err > 0 ? Action::turn_left : Action::turn_right;
  };
  if (dist <= stop_) {
    if (goal_in_view(p, yaw)) return Action::stop;
    // Near enough and the goal point is in line of sight: turn to face what must be in view.
    if (segment_free(*grid_, p, goal_)) {
      const Eigen::Vector2f to = look_at_ - p;
      return turn_towards(wrap_angle(std::atan2(to.y(), to.x()) - yaw));
    }
    // Otherwise the goal is round a corner: keep following the path into view.
  }
  const Eigen::Vector2f d = sight_direction(p);
  if (d.isZero()) return Action::stop;
  const float err = wrap_angle(std::atan2(d.y(), d.x()) - yaw);
  if (std::abs(err) > config_.dead_band + 1e-4f) return turn_towards(err);
  // Inside the dead band a forward step is taken even where it grazes an obstacle (the simulator
  // slides along it): turning there was measured to overshoot and reverse (docs/spatial-sim.md).
  return Action::move_forward;
}

}  // namespace insightmap::spatial
