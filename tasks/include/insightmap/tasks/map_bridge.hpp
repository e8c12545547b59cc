#pragma once
// Bridge from the task layout's MapSpec to the spatial map renderer (spatial/map_render.hpp), so
// the numbers drawn on a map are, by construction, the labels the prompt names: the corpus builder
// and the server render every task map through these functions and hand the returned MapImage
// (pixels + what was drawn) to layout_*(), which checks it.
//
//   navigation m_t, m_{t+1}: local map (16 m, heading up) with trajectory, agent arrow and the
//                            history locations of the spec;
//   scene map (QA / SQA / grounding input): full-scene map, north up, with the view locations;
//   grounding m*: the same scene map plus the target box footprint (never in the input map).

#include "insightmap/tasks/grounding.hpp"
#include "insightmap/tasks/layout.hpp"

#include "insightmap/spatial/map_render.hpp"

#include <optional>
#include <vector>

namespace insightmap::tasks {

spatial::MapVariant to_spatial(MapVariant v);

// Overlay with the spec's markers (world x-y) and labels, plus what the caller adds.
spatial::MapOverlay map_overlay(const MapSpec& spec, const std::vector<Eigen::Vector2f>& trajectory = {},
                                const std::optional<spatial::Pose2>& agent = std::nullopt,
                                const std::optional<WorldBox>& target = std::nullopt);

// Renders geometry + overlay for the spec and records what was drawn. The lowest-level entry
// point (any TopDownMap / MapFrame); the TSDF versions below call it.
MapImage render_task_map(const spatial::TopDownMap& geometry, const spatial::MapFrame& frame, const MapSpec& spec,
                         const std::vector<Eigen::Vector2f>& trajectory, const std::optional<spatial::Pose2>& agent,
                         const std::optional<WorldBox>& target, const spatial::MapStyle& style);

// Navigation local map around `agent` from the TSDF. Variant goal draws spec.goal_world and
// throws std::invalid_argument when it is unset (a goal map without a goal would silently be a
// full map the model was never trained on).
MapImage render_navigation_map(const spatial::Tsdf& tsdf, const spatial::Pose2& agent, float floor_z,
                               const std::vector<Eigen::Vector2f>& trajectory, const MapSpec& spec,
                               const spatial::MapStyle& style);
// Full-scene map over [scene_min, scene_max] (world x-y) from the TSDF; `target` set -> m*.
// Scene maps have no goal: variant goal draws them as full.
MapImage render_scene_map(const spatial::Tsdf& tsdf, const Eigen::Vector2f& scene_min,
                          const Eigen::Vector2f& scene_max, float floor_z, const MapSpec& spec,
                          const spatial::MapStyle& style, const std::optional<WorldBox>& target = std::nullopt);

}  // namespace insightmap::tasks
