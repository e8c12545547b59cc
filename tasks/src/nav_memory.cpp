// NavMemory: per-session TSDF, trajectory and macro-state observations, and the navigation inputs
// built from them the way data::replay_navigation builds training examples.
#include "insightmap/tasks/nav_memory.hpp"

#include "insightmap/tasks/map_bridge.hpp"

#include <opencv2/imgproc.hpp>

#include <stdexcept>

namespace insightmap::tasks {

void NavMemoryConfig::validate() const {
  if (view_px < 8 || view_px > 2048)
    throw std::invalid_argument("NavMemoryConfig::view_px = " + std::to_string(view_px) + ": must be in 8..2048");
  map_style.validate();
  tsdf.validate();
  history.validate();
}

NavMemory::NavMemory(const NavMemoryConfig& config) : config_(config) {
  config_.validate();
  reset();
}
NavMemory::NavMemory(NavMemory&&) noexcept = default;
NavMemory& NavMemory::operator=(NavMemory&&) noexcept = default;
NavMemory::~NavMemory() = default;

void NavMemory::reset() {
  tsdf_ = std::make_unique<spatial::Tsdf>(config_.tsdf);
  views_.clear();
  current_.release();
  states_.clear();
  poses_.clear();
  trajectory_.clear();
  goal_.reset();
}

void NavMemory::observe(const cv::Mat& rgb, const cv::Mat& depth, const spatial::Intrinsics& intrinsics,
                        const Eigen::Isometry3f& T_world_cam, const spatial::AgentState& agent) {
  if (rgb.empty() || rgb.type() != CV_8UC3)
    throw std::invalid_argument("NavMemory::observe: rgb must be a non-empty CV_8UC3 image");
  if (depth.type() != CV_32FC1 || depth.size() != rgb.size())
    throw std::invalid_argument("NavMemory::observe: depth must be CV_32FC1 of the rgb's size " +
                                std::to_string(rgb.cols) + "x" + std::to_string(rgb.rows));
  tsdf_->integrate(depth, rgb, intrinsics, T_world_cam);
  // The history view's pixels, made now with the corpus' resize (clone at the target size,
  // otherwise INTER_AREA) instead of from a full frame kept for the whole session.
  const int px = config_.view_px;
  cv::Mat view;
  if (rgb.cols == px && rgb.rows == px)
    view = rgb.clone();
  else
    cv::resize(rgb, view, cv::Size(px, px), 0, 0, cv::INTER_AREA);
  views_.push_back(std::move(view));
  current_ = rgb.clone();
  states_.push_back(agent);
  poses_.push_back(T_world_cam);
}

void NavMemory::observe_in(const spatial::Simulator& sim, const spatial::AgentState& agent) {
  const Eigen::Isometry3f T = spatial::T_world_cam_from_pose(agent.position, agent.yaw, sim.config().camera_height);
  const spatial::RgbdFrame f = sim.renderer().render_one(T, sim.intrinsics());
  observe(f.rgb, f.depth, spatial::intrinsics_from(sim.intrinsics()), T, agent);
}

void NavMemory::add_position(const Eigen::Vector3f& position_world) { trajectory_.push_back(position_world.head<2>()); }

std::size_t NavMemory::image_bytes() const {
  std::size_t n = current_.total() * current_.elemSize();
  for (const auto& v : views_) n += v.total() * v.elemSize();
  return n;
}

const spatial::Tsdf& NavMemory::tsdf() const { return *tsdf_; }

std::vector<LabelledView> NavMemory::history() const {
  if (states_.empty()) throw std::logic_error("NavMemory::history: no observation yet (call observe first)");
  const HistorySelection sel = sample_history(current_state(), config_.history);
  std::vector<LabelledView> views;
  views.reserve(sel.states.size());
  for (std::size_t h = 0; h < sel.states.size(); ++h) {
    const auto s = static_cast<std::size_t>(sel.states[h]);
    LabelledView v;
    v.rgb = views_[s].clone();
    v.label = sel.labels[h];
    v.position_world = states_[s].position;
    v.yaw = states_[s].yaw;
    views.push_back(std::move(v));
  }
  return views;
}

MapImage NavMemory::render_map(const MapSpec& spec) const {
  if (states_.empty()) throw std::logic_error("NavMemory::render_map: no observation yet (call observe first)");
  const spatial::AgentState& a = states_.back();
  const spatial::Pose2 pose{a.position.x(), a.position.y(), a.yaw};
  if (spec.variant == MapVariant::goal && !spec.goal_world && goal_) {
    MapSpec with_goal = spec;
    with_goal.goal_world = goal_;
    return render_navigation_map(*tsdf_, pose, a.position.z(), trajectory_, with_goal, config_.map_style);
  }
  return render_navigation_map(*tsdf_, pose, a.position.z(), trajectory_, spec, config_.map_style);
}

NavigationInput NavMemory::input(const std::string& instruction) const {
  NavigationInput in;
  in.instruction = instruction;
  in.history = history();
  in.current = current_.clone();
  in.map = render_map(map_spec(in.history, config_.map_variant));
  return in;
}

}  // namespace insightmap::tasks
