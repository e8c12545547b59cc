#pragma once
// Navigation transitions (paper Sec. 4.1): episodes on a scene whose goal is one of several
// plausible targets, an instruction generated from the expert's path, and the replay that turns
// the expert's low-level actions into one Example (h_t, a_t, m_{t+1}) per macro-step.
//
// Replay, per macro state t (state 0 = the start; state t+1 = after macro-action a_t):
//   o_t = RGB-D render at the agent's camera (SimulatorConfig image size), fused into the TSDF;
//   H_t = tasks::sample_history(t): earlier macro states' observations (resized to view_px) with
//         labels 1..n; m_t = local map (heading up, MapStyle::local_extent_m) of the TSDF holding
//         o_0..o_t, trajectory = all low-level positions up to state t, agent at state t, markers
//         of H_t (tasks::map_spec(H_t));
//   a_t = the expert's macro-action; m_{t+1} = the same map drawn after the action: TSDF with
//         o_{t+1} fused, trajectory up to state t+1, agent at state t+1, the SAME markers (H_t),
//         so every label on m_{t+1} is one the context names. For STOP, state t+1 = state t and
//         nothing new is fused.

#include "insightmap/data/example.hpp"
#include "insightmap/data/language.hpp"

#include "insightmap/spatial/episode.hpp"
#include "insightmap/spatial/expert.hpp"
#include "insightmap/spatial/map_render.hpp"
#include "insightmap/spatial/scene.hpp"
#include "insightmap/spatial/simulator.hpp"
#include "insightmap/spatial/tsdf.hpp"
#include "insightmap/tasks/actions.hpp"
#include "insightmap/tasks/config.hpp"

#include <functional>
#include <optional>
#include <random>
#include <string>
#include <vector>

namespace insightmap::data {

struct NavConfig {
  int current_px = 112;           // o_t side (square), rendered at this size
  int view_px = 64;               // history views are o_s resized to this (INTER_AREA)
  int map_px = 64;                // local map side; 16 m / 64 px = 25 cm per pixel
  float map_extent_m = 16.0f;     // local map region (paper: 16 m x 16 m)
  float hfov_deg = 90.0f;
  float min_geodesic = 3.0f;      // metres, start -> goal
  float max_geodesic = 12.0f;
  float goal_radius = 3.0f;       // R2R-CE success radius written into the episode
  float goal_max_offset = 0.7f;   // goal point at most this far from the object's footprint, metres
  int max_history_views = 10;     // TaskConfig::max_history_views
  float history_gamma = 2.0f;
  float voxel_size = 0.08f;       // TSDF voxel, metres
  float long_fraction = 0.5f;     // share of RxR-like long instructions
  int max_attempts = 300;         // start/goal draws per episode before giving up
  tasks::MapVariant map_variant = tasks::MapVariant::full;
  tasks::MacroConfig macro;
  // The expert whose actions are the labels (its forward step and turn angle are taken from the
  // simulator). Corpora built before it was recorded read back as ExpertConfig::legacy().
  spatial::ExpertConfig expert;
  void validate() const;          // throws std::invalid_argument naming the field and value
};

// The expert of a navigation corpus on `sim` for the goal of `ep` (look-at: the goal object's
// centre when `scene` has it): config.expert with the simulator's motion.
spatial::ShortestPathExpert corpus_expert(const spatial::Scene& scene, const spatial::Simulator& sim,
                                          const spatial::Episode& episode, int goal_object, const NavConfig& config);

// Simulator settings the corpus uses (no per-step rendering; replay renders macro states only).
spatial::SimulatorConfig nav_simulator_config(const NavConfig& config);
spatial::MapStyle nav_map_style(const NavConfig& config);
spatial::TsdfConfig corpus_tsdf_config(float voxel_size);

struct NavEpisode {
  spatial::Episode episode;               // start, goal, reference path (expert states), instruction
  int goal_object = 0;                    // ObjectInfo::id
  std::vector<int> distractors;           // same-category objects (plausible targets)
  bool nearer_distractor = false;         // a distractor is geodesically nearer the start than the goal
  std::vector<spatial::Action> actions;   // the expert's low-level actions, ending with STOP
  std::vector<spatial::AgentState> trajectory;  // start + one state per action
  InstructionStyle style = InstructionStyle::short_r2r;
  RouteFacts facts;
};

// Draws one episode on `sim`'s scene: goal object of a category with >= 2 instances, referred to
// uniquely; start so the geodesic distance is in range and (for the first 2/3 of the attempts) a
// same-category distractor is nearer the start than the goal; the expert reaches the goal. The
// simulator is reset and stepped (it must have config.render = false). nullopt if no attempt works.
std::optional<NavEpisode> sample_navigation_episode(const spatial::Scene& scene, spatial::Simulator& sim,
                                                    std::mt19937_64& rng, const NavConfig& config,
                                                    const std::string& episode_id);

// The local map for an agent state (geometry from `tsdf`, trajectory, the markers of `spec`).
tasks::MapImage navigation_map(const spatial::Tsdf& tsdf, const spatial::AgentState& agent,
                               const std::vector<Eigen::Vector2f>& trajectory_xy, const tasks::MapSpec& spec,
                               const NavConfig& config);

// Replays the episode (see the top of this file) and calls sink once per macro-step, in order,
// for at most max_examples steps (< 0: all). Returns how many examples it produced.
int replay_navigation(const spatial::Scene& scene, const spatial::Simulator& sim, const NavEpisode& ep,
                      const NavConfig& config, const std::string& split, int max_examples,
                      const std::function<void(Example&&)>& sink);

}  // namespace insightmap::data
