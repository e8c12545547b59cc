// Navigation episodes with plausible distractors, and their replay into macro-step examples.
#include "insightmap/data/navigation.hpp"

#include "insightmap/spatial/camera.hpp"
#include "insightmap/tasks/history.hpp"
#include "insightmap/tasks/map_bridge.hpp"

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <stdexcept>

namespace insightmap::data {

namespace {

constexpr float kPi = 3.14159265358979f;

nlohmann::json state_json(const spatial::AgentState& s) {
  return nlohmann::json::array({s.position.x(), s.position.y(), s.position.z(), s.yaw});
}

cv::Mat resized(const cv::Mat& rgb, int px) {
  if (rgb.cols == px && rgb.rows == px) return rgb.clone();
  cv::Mat out;
  cv::resize(rgb, out, cv::Size(px, px), 0, 0, cv::INTER_AREA);
  return out;
}

}  // namespace

void NavConfig::validate() const {
  auto bad = [](const std::string& f, double v, const std::string& why) {
    throw std::invalid_argument("NavConfig::" + f + " = " + std::to_string(v) + ": " + why);
  };
  if (current_px < 16 || current_px > 1024) bad("current_px", current_px, "must be in 16..1024");
  if (view_px < 16 || view_px > 1024) bad("view_px", view_px, "must be in 16..1024");
  if (map_px < 16 || map_px > 2048) bad("map_px", map_px, "must be in 16..2048");
  if (!(map_extent_m > 1.0f)) bad("map_extent_m", map_extent_m, "must be > 1");
  if (!(hfov_deg > 10.0f && hfov_deg < 170.0f)) bad("hfov_deg", hfov_deg, "must be in (10, 170)");
  if (!(min_geodesic > 0.5f)) bad("min_geodesic", min_geodesic, "must be > 0.5 m");
  if (!(max_geodesic > min_geodesic)) bad("max_geodesic", max_geodesic, "must be > min_geodesic");
  if (!(goal_radius > 0.0f)) bad("goal_radius", goal_radius, "must be > 0");
  if (max_history_views < 1 || max_history_views > 64) bad("max_history_views", max_history_views, "must be in 1..64");
  if (!(history_gamma >= 1.0f)) bad("history_gamma", history_gamma, "must be >= 1");
  if (!(voxel_size >= 0.02f && voxel_size <= 0.5f)) bad("voxel_size", voxel_size, "must be in [0.02, 0.5] m");
  if (!(long_fraction >= 0.0f && long_fraction <= 1.0f)) bad("long_fraction", long_fraction, "must be in [0, 1]");
  if (max_attempts < 1) bad("max_attempts", max_attempts, "must be >= 1");
  macro.validate();
  expert.validate();
}

namespace {
spatial::ExpertConfig with_motion(spatial::ExpertConfig ec, const spatial::SimulatorConfig& sc) {
  ec.forward_step = sc.forward_step;  // the expert must plan with the simulator's motion
  ec.turn_angle = sc.turn_angle;
  return ec;
}
std::optional<Eigen::Vector2f> object_centre(const spatial::Scene& scene, int object_id) {
  const spatial::ObjectInfo* o = scene.find_object(object_id);
  if (!o) return std::nullopt;
  return Eigen::Vector2f(0.5f * (o->box_min + o->box_max).head<2>());
}
}  // namespace

spatial::ShortestPathExpert corpus_expert(const spatial::Scene& scene, const spatial::Simulator& sim,
                                          const spatial::Episode& episode, int goal_object, const NavConfig& config) {
  if (episode.goals.empty()) throw std::invalid_argument("episode " + episode.episode_id + " has no goal");
  const spatial::EpisodeGoal& g = episode.goals.front();
  return spatial::ShortestPathExpert(sim.navgrid(), g.position.head<2>(), g.radius, with_motion(config.expert, sim.config()),
                                     object_centre(scene, goal_object));
}

spatial::SimulatorConfig nav_simulator_config(const NavConfig& config) {
  spatial::SimulatorConfig s;
  s.image_width = s.image_height = config.current_px;
  s.hfov_deg = config.hfov_deg;
  s.render = false;
  s.forward_step = config.macro.forward_step_m;
  s.turn_angle = config.macro.turn_step_deg * kPi / 180.0f;
  s.renderer.threads = 1;  // parallelism is across scenes (one worker per scene)
  return s;
}

spatial::MapStyle nav_map_style(const NavConfig& config) {
  spatial::MapStyle st;
  st.size_px = config.map_px;
  st.local_extent_m = config.map_extent_m;
  return st;
}

spatial::TsdfConfig corpus_tsdf_config(float voxel_size) {
  spatial::TsdfConfig t;
  t.voxel_size = voxel_size;
  t.num_threads = 1;
  t.max_depth = 12.0f;
  return t;
}

std::optional<NavEpisode> sample_navigation_episode(const spatial::Scene& scene, spatial::Simulator& sim,
                                                    std::mt19937_64& rng, const NavConfig& config,
                                                    const std::string& episode_id) {
  const spatial::NavGrid& grid = sim.navgrid();
  // Goal candidates: objects with a same-category twin and a unique reference, and a navigable
  // goal point next to their footprint.
  struct Candidate {
    int id;
    ObjectRef ref;
    Eigen::Vector2f goal;
    std::vector<int> twins;
  };
  std::vector<Candidate> cands;
  std::vector<std::pair<int, Eigen::Vector2f>> goal_points;  // every object with a goal point
  for (const auto& o : scene.objects) {
    const Eigen::Vector2f c = 0.5f * (o.box_min + o.box_max).head<2>();
    const auto g = grid.snap(c);
    if (!g || footprint_distance(o, *g) > config.goal_max_offset) continue;
    goal_points.emplace_back(o.id, *g);
  }
  for (const auto& [id, g] : goal_points) {
    const spatial::ObjectInfo* o = scene.find_object(id);
    std::vector<int> twins;
    for (const auto& [id2, g2] : goal_points)
      if (id2 != id && scene.find_object(id2)->category == o->category) twins.push_back(id2);
    if (twins.empty()) continue;
    const auto ref = unique_reference(scene, id);
    if (!ref) continue;
    cands.push_back({id, *ref, g, twins});
  }
  if (cands.empty()) return std::nullopt;
  int ncomp = 0;
  const std::vector<int> comps = grid.components(&ncomp);
  std::vector<int> sizes(static_cast<std::size_t>(std::max(ncomp, 1)), 0);
  for (int c : comps)
    if (c >= 0) ++sizes[static_cast<std::size_t>(c)];
  const int biggest = static_cast<int>(std::max_element(sizes.begin(), sizes.end()) - sizes.begin());

  for (int attempt = 0; attempt < config.max_attempts; ++attempt) {
    const bool want_nearer = attempt < 2 * config.max_attempts / 3;
    const Candidate& cand = cands[pick(rng, cands.size())];
    // Start: a random navigable cell of the largest component with some clearance.
    const int ix = static_cast<int>(pick(rng, static_cast<std::size_t>(grid.width())));
    const int iy = static_cast<int>(pick(rng, static_cast<std::size_t>(grid.height())));
    if (!grid.navigable(ix, iy) || comps[grid.index(ix, iy)] != biggest) continue;
    const Eigen::Vector2f start = grid.centre_of(ix, iy);
    if (grid.clearance_at(start) < grid.config().agent_radius + 0.1f) continue;
    const std::vector<float> field = grid.distance_field(start);
    const float d_goal = grid.sample(field, cand.goal);
    if (!std::isfinite(d_goal) || d_goal < config.min_geodesic || d_goal > config.max_geodesic) continue;
    bool nearer = false;
    for (int t : cand.twins)
      for (const auto& [id2, g2] : goal_points)
        if (id2 == t && grid.sample(field, g2) < d_goal) nearer = true;
    if (want_nearer && !nearer) continue;
    // Expert rollout.
    const spatial::ShortestPathExpert expert(grid, cand.goal, config.goal_radius,
                                             with_motion(config.expert, sim.config()), object_centre(scene, cand.id));
    const float yaw = spatial::wrap_angle(static_cast<float>(pick(rng, 24)) * kPi / 12.0f);
    sim.reset(spatial::AgentState{Eigen::Vector3f(start.x(), start.y(), grid.floor_z()), yaw});
    std::vector<spatial::Action> actions;
    while (!sim.done()) {
      const spatial::Action a = expert.next_action(sim.state().position.head<2>(), sim.state().yaw);
      actions.push_back(a);
      sim.step(a);
    }
    if (actions.empty() || actions.back() != spatial::Action::stop) continue;
    if (expert.distance_to_goal(sim.state().position.head<2>()) > expert.stop_distance()) continue;

    NavEpisode ep;
    ep.goal_object = cand.id;
    ep.distractors = cand.twins;
    ep.nearer_distractor = nearer;
    ep.actions = actions;
    ep.trajectory = sim.trajectory();
    ep.style = uniform01(rng) < config.long_fraction ? InstructionStyle::long_rxr : InstructionStyle::short_r2r;
    spatial::Episode& e = ep.episode;
    e.episode_id = episode_id;
    e.scene_id = scene.id;
    e.start_position = ep.trajectory.front().position;
    e.start_yaw = ep.trajectory.front().yaw;
    e.goals = {spatial::EpisodeGoal{Eigen::Vector3f(cand.goal.x(), cand.goal.y(), grid.floor_z()), config.goal_radius}};
    for (std::size_t i = 0; i < ep.trajectory.size(); i += 2) e.reference_path.push_back(ep.trajectory[i].position);
    e.reference_path.push_back(ep.trajectory.back().position);
    e.geodesic_distance = d_goal;
    e.instruction_text =
        route_instruction(scene, ep.trajectory, ep.actions, cand.id, cand.ref, ep.style, rng, &ep.facts);
    return ep;
  }
  return std::nullopt;
}

tasks::MapImage navigation_map(const spatial::Tsdf& tsdf, const spatial::AgentState& agent,
                               const std::vector<Eigen::Vector2f>& trajectory_xy, const tasks::MapSpec& spec,
                               const NavConfig& config) {
  const spatial::Pose2 pose{agent.position.x(), agent.position.y(), agent.yaw};
  return tasks::render_navigation_map(tsdf, pose, agent.position.z(), trajectory_xy, spec, nav_map_style(config));
}

int replay_navigation(const spatial::Scene& scene, const spatial::Simulator& sim, const NavEpisode& ep,
                      const NavConfig& config, const std::string& split, int max_examples,
                      const std::function<void(Example&&)>& sink) {
  const std::vector<tasks::MacroStep> macros = tasks::group_actions(ep.actions, config.macro);
  const float cam_h = sim.config().camera_height;
  const auto intr = sim.intrinsics();
  spatial::Tsdf tsdf(corpus_tsdf_config(config.voxel_size));
  // Observations per macro state (state k = before macro k; state K = after the last one).
  std::vector<cv::Mat> obs;
  std::vector<double> goal_share;
  std::vector<spatial::AgentState> states;
  std::vector<Eigen::Isometry3f> poses;
  auto observe = [&](const spatial::AgentState& s) {
    const Eigen::Isometry3f T = spatial::T_world_cam_from_pose(s.position, s.yaw, cam_h);
    const spatial::RgbdFrame f = sim.renderer().render_one(T, intr);
    tsdf.integrate(f.depth, f.rgb, spatial::intrinsics_from(intr), T);
    obs.push_back(f.rgb);
    // Share of o_t's pixels showing the goal object: the label audit's "goal in view".
    goal_share.push_back(f.instance.empty() ? -1.0
                                            : static_cast<double>(cv::countNonZero(f.instance == ep.goal_object)) /
                                                  static_cast<double>(f.instance.total()));
    states.push_back(s);
    poses.push_back(T);
  };
  auto traj_upto = [&](int low_index) {
    std::vector<Eigen::Vector2f> xy;
    for (int i = 0; i <= low_index && i < static_cast<int>(ep.trajectory.size()); ++i)
      xy.push_back(ep.trajectory[i].position.head<2>());
    return xy;
  };
  tasks::HistorySamplerConfig hc{config.max_history_views, config.history_gamma};
  std::vector<int> low;
  for (auto a : ep.actions) low.push_back(static_cast<int>(a));
  observe(ep.trajectory[static_cast<std::size_t>(macros.front().first)]);
  int made = 0;
  for (std::size_t k = 0; k < macros.size(); ++k) {
    if (max_examples >= 0 && made >= max_examples) break;
    const tasks::MacroStep& m = macros[k];
    const int t = static_cast<int>(k);
    const tasks::HistorySelection hist = tasks::sample_history(t, hc);
    Example ex;
    ex.task = tasks::TaskKind::navigation;
    ex.id = ep.episode.episode_id + "/" + std::to_string(t);
    ex.scene_id = scene.id;
    ex.split = split;
    ex.instruction = ep.episode.instruction_text;
    for (std::size_t h = 0; h < hist.states.size(); ++h) {
      const int s = hist.states[h];
      tasks::LabelledView v;
      v.rgb = resized(obs[static_cast<std::size_t>(s)], config.view_px);
      v.label = hist.labels[h];
      v.position_world = states[static_cast<std::size_t>(s)].position;
      v.yaw = states[static_cast<std::size_t>(s)].yaw;
      ex.views.push_back(v);
      ex.view_poses.push_back(poses[static_cast<std::size_t>(s)]);
    }
    ex.current = obs[k].clone();
    tasks::MapSpec spec = tasks::map_spec(ex.views, config.map_variant);
    if (config.map_variant == tasks::MapVariant::goal) spec.goal_world = ep.episode.goals[0].position;  // diagnostic
    ex.map = navigation_map(tsdf, states[k], traj_upto(m.first), spec, config);
    ex.action = m.action;
    // After the action: the next macro state (fuses o_{t+1}); STOP stays where it is.
    const bool is_stop = m.action.type == spatial::Action::stop;
    const int after_low = is_stop ? m.first : m.first + m.action.steps;
    const spatial::AgentState after = ep.trajectory[static_cast<std::size_t>(after_low)];
    if (!is_stop) observe(after);
    ex.target_map = navigation_map(tsdf, after, traj_upto(after_low), spec, config).rgb;
    ex.meta = {{"episode_id", ep.episode.episode_id},
               {"step", t},
               {"macro_first", m.first},
               {"low_actions", std::vector<int>(low.begin() + m.first, low.begin() + m.first + m.action.steps)},
               {"episode_actions", low},
               {"agent_before", state_json(states[k])},
               {"agent_after", state_json(after)},
               {"history_states", hist.states},
               {"goal_object", ep.goal_object},
               {"goal_position", {ep.episode.goals[0].position.x(), ep.episode.goals[0].position.y()}},
               {"distractors", ep.distractors},
               {"nearer_distractor", ep.nearer_distractor},
               {"style", style_name(ep.style)},
               {"route_rooms", ep.facts.rooms},
               {"route_landmarks", ep.facts.landmarks},
               {"route_turns", ep.facts.turns},
               {"start", state_json(ep.trajectory.front())},
               {"geodesic_distance", ep.episode.geodesic_distance},
               {"goal_pixel_share", goal_share[k]}};
    sink(std::move(ex));
    ++made;
  }
  return made;
}

}  // namespace insightmap::data
