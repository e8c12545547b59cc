#include "insightmap/tasks/map_bridge.hpp"

#include <stdexcept>

namespace insightmap::tasks {

spatial::MapVariant to_spatial(MapVariant v) {
  switch (v) {
    case MapVariant::full: return spatial::MapVariant::kFull;
    case MapVariant::unnumbered: return spatial::MapVariant::kUnnumbered;
    case MapVariant::blank: return spatial::MapVariant::kBlank;
    case MapVariant::goal: return spatial::MapVariant::kGoal;
  }
  return spatial::MapVariant::kFull;
}

spatial::MapOverlay map_overlay(const MapSpec& spec, const std::vector<Eigen::Vector2f>& trajectory,
                                const std::optional<spatial::Pose2>& agent, const std::optional<WorldBox>& target) {
  spatial::MapOverlay o;
  o.trajectory = trajectory;
  for (const MapMarker& m : spec.markers) {
    o.locations.push_back(m.position_world.head<2>());
    o.labels.push_back(m.label);
  }
  o.agent = agent;
  if (spec.variant == MapVariant::goal && spec.goal_world) o.goal = spec.goal_world->head<2>();
  if (target) {
    spatial::TargetBox box;
    box.centre = target->centre();
    box.size = target->size();
    box.yaw = 0.0f;  // WorldBox is axis-aligned in the world frame
    o.target = box;
  }
  return o;
}

namespace {

MapImage wrap(cv::Mat rgb, const MapSpec& spec) {
  MapImage m;
  m.rgb = std::move(rgb);
  m.variant = spec.variant;
  m.drawn_labels = drawn_labels(spec);
  return m;
}

}  // namespace

MapImage render_task_map(const spatial::TopDownMap& geometry, const spatial::MapFrame& frame, const MapSpec& spec,
                         const std::vector<Eigen::Vector2f>& trajectory, const std::optional<spatial::Pose2>& agent,
                         const std::optional<WorldBox>& target, const spatial::MapStyle& style) {
  return wrap(spatial::render_map(geometry, frame, map_overlay(spec, trajectory, agent, target), to_spatial(spec.variant),
                                  style),
              spec);
}

MapImage render_navigation_map(const spatial::Tsdf& tsdf, const spatial::Pose2& agent, float floor_z,
                               const std::vector<Eigen::Vector2f>& trajectory, const MapSpec& spec,
                               const spatial::MapStyle& style) {
  if (spec.variant == MapVariant::goal && !spec.goal_world) {
    throw std::invalid_argument(
        "render_navigation_map: map variant 'goal' is a diagnostic variant that needs the episode's goal "
        "(MapSpec::goal_world; NavMemory::set_goal), and none was given. A server never knows the goal: serve a "
        "checkpoint trained with map_variant 'full', 'unnumbered' or 'blank'");
  }
  return wrap(spatial::render_local_map(tsdf, agent, floor_z, map_overlay(spec, trajectory, agent), to_spatial(spec.variant),
                                        style),
              spec);
}

MapImage render_scene_map(const spatial::Tsdf& tsdf, const Eigen::Vector2f& scene_min,
                          const Eigen::Vector2f& scene_max, float floor_z, const MapSpec& spec,
                          const spatial::MapStyle& style, const std::optional<WorldBox>& target) {
  return wrap(spatial::render_scene_map(tsdf, scene_min, scene_max, floor_z, map_overlay(spec, {}, std::nullopt, target),
                                        to_spatial(spec.variant), style),
              spec);
}

}  // namespace insightmap::tasks
