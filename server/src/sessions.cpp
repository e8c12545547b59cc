#include "insightmap/server/sessions.hpp"

#include "insightmap/data/navigation.hpp"
#include "insightmap/spatial/tsdf.hpp"
#include "insightmap/tasks/history.hpp"
#include "insightmap/tasks/layout.hpp"
#include "insightmap/tasks/map_bridge.hpp"
#include "insightmap/tasks/nav_memory.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

namespace insightmap::server {

namespace {

// `bits` random bits as hex, each draw from the OS's random source (libstdc++'s random_device reads
// getrandom / /dev/urandom): ids nobody can predict from ids they have seen.
std::string random_hex(int bits) {
  static std::mutex m;
  static std::random_device dev;
  std::lock_guard<std::mutex> lock(m);
  std::string out;
  for (int i = 0; i < bits / 32; ++i) {
    char buf[9];
    std::snprintf(buf, sizeof(buf), "%08x", static_cast<unsigned>(dev()));
    out += buf;
  }
  return out;
}

float yaw_of_camera(const Eigen::Isometry3f& T_world_cam) {
  const Eigen::Vector3f fwd = T_world_cam.rotation() * Eigen::Vector3f::UnitZ();
  return std::atan2(fwd.y(), fwd.x());
}

spatial::Intrinsics to_intrinsics(const PinholeCamera& c) {
  spatial::Intrinsics k;
  k.width = c.width;
  k.height = c.height;
  k.fx = c.fx;
  k.fy = c.fy;
  k.cx = c.cx;
  k.cy = c.cy;
  return k;
}

}  // namespace

void SessionConfig::validate() const {
  if (max_sessions < 1) throw std::invalid_argument("session.max_sessions must be >= 1");
  if (idle_timeout_ms < 1) throw std::invalid_argument("session.idle_timeout_ms must be >= 1");
  if (max_history_views < 1) throw std::invalid_argument("session.max_history_views must be >= 1");
  if (view_px < 8 || map_px < 8) throw std::invalid_argument("session.view_px and session.map_px must be >= 8");
  if (!(voxel_size > 0.0f)) throw std::invalid_argument("session.voxel_size must be > 0");
  if (!(map_extent_m > 0.0f)) throw std::invalid_argument("session.map_extent_m must be > 0");
}

data::StaticConfig SceneConfig::statics() const {
  data::StaticConfig st = corpus;
  st.qa_views = static_cast<int>(max_views);
  st.grounding_views = static_cast<int>(grounding_views);
  st.view_px = view_px;
  st.map_px = map_px;
  st.render_px = std::max(st.render_px, view_px);
  st.voxel_size = voxel_size;
  st.map_variant = map_variant;
  return st;
}

void SceneConfig::validate() const {
  if (max_scenes < 1) throw std::invalid_argument("scene.max_scenes must be >= 1");
  if (evict_idle_ms < 0) throw std::invalid_argument("scene.evict_idle_ms = " + std::to_string(evict_idle_ms) + ": must be >= 0");
  if (max_upload_views < 1 || max_upload_views > 1024)
    throw std::invalid_argument("scene.max_upload_views = " + std::to_string(max_upload_views) + ": must be in 1..1024");
  if (max_proposals > 4096)
    throw std::invalid_argument("scene.max_proposals = " + std::to_string(max_proposals) + ": must be in 0..4096");
  if (max_views < 1 || max_views > 64)
    throw std::invalid_argument("scene.max_views = " + std::to_string(max_views) + ": must be in 1..64");
  if (grounding_views < 1 || grounding_views > max_views)
    throw std::invalid_argument("scene.grounding_views = " + std::to_string(grounding_views) +
                                ": must be in 1..scene.max_views (" + std::to_string(max_views) + ")");
  if (view_px < 8 || map_px < 8) throw std::invalid_argument("scene.view_px and scene.map_px must be >= 8");
  if (!(voxel_size > 0.0f)) throw std::invalid_argument("scene.voxel_size must be > 0");
  try {
    statics().validate();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("scene: ") + e.what());
  }
}

namespace {
// The corpus' navigation memory settings (eval's memory_config_for does the same for closed-loop
// evaluation) with the session config's values: one source, so served inputs match training.
tasks::NavMemoryConfig memory_config(const SessionConfig& sc) {
  data::NavConfig nav;
  nav.view_px = sc.view_px;
  nav.map_px = sc.map_px;
  nav.map_extent_m = sc.map_extent_m;
  nav.voxel_size = sc.voxel_size;
  nav.max_history_views = static_cast<int>(sc.max_history_views);
  nav.history_gamma = sc.history_gamma;
  tasks::NavMemoryConfig m;
  m.view_px = nav.view_px;
  m.map_style = data::nav_map_style(nav);
  m.tsdf = data::corpus_tsdf_config(nav.voxel_size);
  m.tsdf.num_threads = 1;  // endpoint threads already run sessions in parallel
  m.history = tasks::HistorySamplerConfig{nav.max_history_views, nav.history_gamma};
  m.map_variant = sc.map_variant;
  return m;
}
}  // namespace

NavSession::NavSession(std::string id, std::string instruction, const PinholeCamera& camera,
                       const SessionConfig& config, std::size_t max_steps, int idle_timeout_ms, bool return_map,
                       std::string owner)
    : id_(std::move(id)), instruction_(std::move(instruction)), owner_(std::move(owner)), camera_(camera), config_(config),
      max_steps_(max_steps), idle_timeout_ms_(idle_timeout_ms), return_map_(return_map),
      memory_(std::make_unique<tasks::NavMemory>(memory_config(config))) {}

NavSession::~NavSession() = default;

double NavSession::observe(const FrameInput& frame) {
  const auto t0 = Clock::now();
  if (frame.rgb.cols != camera_.width || frame.rgb.rows != camera_.height)
    throw std::invalid_argument(std::string(frame.rgb.cols != camera_.width ? "observe.frame.rgb.width"
                                                                            : "observe.frame.rgb.height") +
                                ": frame is " + std::to_string(frame.rgb.cols) + "x" +
                                std::to_string(frame.rgb.rows) + " but the session camera is " +
                                std::to_string(camera_.width) + "x" + std::to_string(camera_.height));
  if (frame.depth_m.size() != frame.rgb.size())
    throw std::invalid_argument(std::string(frame.depth_m.cols != frame.rgb.cols ? "observe.frame.depth.width"
                                                                                 : "observe.frame.depth.height") +
                                ": depth is " + std::to_string(frame.depth_m.cols) + "x" +
                                std::to_string(frame.depth_m.rows) + " but rgb is " + std::to_string(frame.rgb.cols) +
                                "x" + std::to_string(frame.rgb.rows));
  std::lock_guard<std::mutex> lock(mutex_);
  if (static_cast<std::int64_t>(frame.step) <= last_step_)
    throw std::invalid_argument("observe.frame.step: step " + std::to_string(frame.step) +
                                " is not after the last observed step " + std::to_string(last_step_));
  if (steps_ >= max_steps_)
    throw std::invalid_argument("observe.frame.step: the session reached its limit of " + std::to_string(max_steps_) +
                                " steps");
  // Each frame is one macro state: the agent stands on the floor below the camera, facing its yaw.
  spatial::AgentState agent;
  agent.position = frame.T_world_cam.translation();
  agent.position.z() = config_.floor_z;
  agent.yaw = yaw_of_camera(frame.T_world_cam);
  memory_->add_position(agent.position);
  memory_->observe(frame.rgb, frame.depth_m, to_intrinsics(camera_), frame.T_world_cam, agent);
  last_T_world_cam_ = frame.T_world_cam;
  map_rgb_ = memory_->render_map(tasks::map_spec(memory_->history(), memory_->config().map_variant)).rgb;
  ++steps_;
  last_step_ = frame.step;
  last_active_ = Clock::now();
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

std::shared_ptr<const NavSnapshot> NavSession::snapshot() const {
  std::lock_guard<std::mutex> lock(mutex_);
  if (steps_ == 0) throw std::invalid_argument("act.session_id: no frame observed yet in session " + id_);
  // What NavMemory::input() gives, without drawing the map again: observe() drew m_t (map_rgb_)
  // with the same spec.
  const std::vector<tasks::LabelledView> history = memory_->history();
  auto s = std::make_shared<NavSnapshot>();
  s->session_id = id_;
  s->instruction = instruction_;
  s->step = static_cast<std::uint32_t>(last_step_);
  // H_t as the corpus samples it: earlier states only (o_t is shown separately), labels 1..n.
  const auto& poses = memory_->poses();
  const auto sel = tasks::sample_history(memory_->current_state(), memory_->config().history);
  for (std::size_t k = 0; k < history.size(); ++k) {
    View v;
    v.rgb = history[k].rgb;
    v.label = history[k].label;
    v.yaw = history[k].yaw;
    v.camera = camera_;
    const int state = k < sel.states.size() ? sel.states[k] : -1;
    if (state >= 0 && state < static_cast<int>(poses.size())) {
      v.T_world_cam = poses[static_cast<std::size_t>(state)];
    } else {
      v.T_world_cam.translation() = history[k].position_world;
    }
    s->history.push_back(v);
  }
  s->current_rgb = memory_->current_frame().clone();
  s->map_rgb = map_rgb_.clone();
  s->T_world_cam = last_T_world_cam_;
  return s;
}

cv::Mat NavSession::local_map() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return map_rgb_.clone();
}
std::uint32_t NavSession::steps() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return steps_;
}
std::uint32_t NavSession::last_step() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return last_step_ < 0 ? 0 : static_cast<std::uint32_t>(last_step_);
}
std::size_t NavSession::history_views() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return steps_ == 0 ? 0 : memory_->history().size();
}
void NavSession::touch() {
  std::lock_guard<std::mutex> lock(mutex_);
  last_active_ = Clock::now();
}
Clock::time_point NavSession::last_active() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return last_active_;
}

SessionStore::SessionStore(const SessionConfig& config) : config_(config), boot_id_(random_hex(32)) {
  config_.validate();
}

bool SessionStore::from_earlier_boot(const std::string& id) const {
  // "nav-<8 hex boot id>-<32 hex>"
  if (id.size() != 4 + 8 + 1 + 32 || id.rfind("nav-", 0) != 0 || id[12] != '-') return false;
  return id.compare(4, 8, boot_id_) != 0;
}

std::shared_ptr<NavSession> SessionStore::open(const std::string& instruction, const PinholeCamera& camera,
                                               std::size_t max_steps, int idle_timeout_ms, bool return_map,
                                               const std::string& owner) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (sessions_.size() >= config_.max_sessions)
    throw std::runtime_error("too many sessions (" + std::to_string(sessions_.size()) + "/" +
                             std::to_string(config_.max_sessions) + "); close one or wait for idle expiry");
  const std::string id = "nav-" + boot_id_ + "-" + random_hex(128);
  auto s = std::make_shared<NavSession>(id, instruction, camera, config_, max_steps ? max_steps : config_.max_steps,
                                        idle_timeout_ms > 0 ? idle_timeout_ms : config_.idle_timeout_ms, return_map,
                                        owner);
  sessions_[id] = s;
  return s;
}

std::shared_ptr<NavSession> SessionStore::find(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = sessions_.find(id);
  return it == sessions_.end() ? nullptr : it->second;
}

bool SessionStore::close(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  return sessions_.erase(id) > 0;
}

std::size_t SessionStore::expire_idle() {
  const auto now = Clock::now();
  std::lock_guard<std::mutex> lock(mutex_);
  std::size_t n = 0;
  for (auto it = sessions_.begin(); it != sessions_.end();) {
    if (now - it->second->last_active() > std::chrono::milliseconds(it->second->idle_timeout_ms())) {
      it = sessions_.erase(it);
      ++n;
    } else {
      ++it;
    }
  }
  return n;
}

std::size_t SessionStore::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return sessions_.size();
}

SceneStore::SceneStore(const SceneConfig& config) : config_(config) { config_.validate(); }

std::shared_ptr<const SceneData> SceneStore::add(std::vector<SceneViewInput> views) {
  if (views.empty()) throw std::invalid_argument("upload_scene.views: no views and no scene_name");
  ensure_room();
  std::vector<data::SceneFrame> frames(views.size());
  for (std::size_t i = 0; i < views.size(); ++i) {
    frames[i].rgb = views[i].rgb;
    frames[i].depth = views[i].depth_m;
    frames[i].intrinsics = to_intrinsics(views[i].camera);
    frames[i].T_world_cam = views[i].T_world_cam;
  }
  return build(frames, config_.floor_z);
}

std::shared_ptr<const SceneData> SceneStore::build(const std::vector<data::SceneFrame>& frames, float floor_z) {
  const data::StaticConfig st = config_.statics();
  data::SceneViews sv;
  try {
    sv = data::build_scene_views(frames, st, floor_z);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("upload_scene.views: ") + e.what());
  }
  const int n = static_cast<int>(sv.views.size());
  const int ng = std::min(st.grounding_views, n);
  auto scene = std::make_shared<SceneData>();
  scene->input_views = frames.size();
  for (int k = 0; k < n; ++k) {
    const auto& f = frames[static_cast<std::size_t>(sv.frame_indices[static_cast<std::size_t>(k)])];
    View v;
    v.rgb = sv.views[static_cast<std::size_t>(k)].rgb;
    v.label = sv.views[static_cast<std::size_t>(k)].label;
    v.T_world_cam = sv.poses[static_cast<std::size_t>(k)];
    v.camera = {f.intrinsics.width, f.intrinsics.height, f.intrinsics.fx, f.intrinsics.fy, f.intrinsics.cx,
                f.intrinsics.cy};
    v.yaw = sv.views[static_cast<std::size_t>(k)].yaw;
    scene->views.push_back(v);
  }
  // The maps as the corpus draws them (data/src/corpus.cpp: scene_map over every view for QA / SQA,
  // over the first grounding_views for grounding).
  scene->qa = {sv.views, data::scene_map(sv, n, std::nullopt, st)};
  scene->ground = {std::vector<tasks::LabelledView>(sv.views.begin(), sv.views.begin() + ng),
                   data::scene_map(sv, ng, std::nullopt, st)};
  scene->map_rgb = scene->qa.map.rgb;
  return insert(std::move(scene));
}

#ifdef INSIGHTMAP_SERVER_HAVE_SIM
// named_scenes.cpp: the candidate frames of "procedural:<seed>" and the floor they stand on.
std::vector<data::SceneFrame> render_named_scene(const std::string& name, const data::StaticConfig& statics,
                                                 float* floor_z);
#endif

std::shared_ptr<const SceneData> SceneStore::add_named(const std::string& name) {
  ensure_room();
#ifdef INSIGHTMAP_SERVER_HAVE_SIM
  float floor_z = 0.0f;
  const std::vector<data::SceneFrame> frames = render_named_scene(name, config_.statics(), &floor_z);
  return build(frames, floor_z);
#else
  throw std::invalid_argument("upload_scene.scene_name: cannot build '" + name +
                              "': this server was built without the spatial simulator; upload views instead");
#endif
}

tasks::Context scene_request_context(const ModelRequest& r, const tasks::TaskConfig& task) {
  if (!r.scene) throw std::invalid_argument("scene request without a scene");
  switch (r.task) {
    case Task::qa: return tasks::layout_qa({r.scene->qa, r.text}, std::nullopt, task);
    case Task::sqa: return tasks::layout_situated_qa({r.scene->qa, r.situation, r.text}, std::nullopt, task);
    case Task::ground: return tasks::layout_grounding({r.scene->ground, r.text}, std::nullopt, task);
    case Task::nav:
    case Task::imagine: break;
  }
  throw std::invalid_argument(std::string("scene_request_context: task '") + task_name(r.task) +
                              "' is not a scene task; scene tasks: qa, sqa, ground");
}

std::shared_ptr<const SceneData> SceneStore::insert(std::shared_ptr<SceneData> scene) {
  std::lock_guard<std::mutex> lock(mutex_);
  make_room_locked();  // again: another upload may have taken the room while this one was fused
  scene->id = "scene-" + std::to_string(next_++) + "-" + random_hex(128);
  scenes_[scene->id] = {scene, std::chrono::steady_clock::now()};
  return scene;
}

void SceneStore::ensure_room() {
  std::lock_guard<std::mutex> lock(mutex_);
  make_room_locked();
}

void SceneStore::make_room_locked() {
  if (scenes_.size() < config_.max_scenes) return;
  const auto now = std::chrono::steady_clock::now();
  auto victim = scenes_.end();
  for (auto it = scenes_.begin(); it != scenes_.end(); ++it) {
    const bool held = it->second.scene.use_count() > 1;  // a request or a reply still uses it
    const bool idle = now - it->second.last_used >= std::chrono::milliseconds(config_.evict_idle_ms);
    if (!held && idle && (victim == scenes_.end() || it->second.last_used < victim->second.last_used)) victim = it;
  }
  if (victim == scenes_.end())
    throw std::runtime_error("too many scenes (" + std::to_string(scenes_.size()) + "/" +
                             std::to_string(config_.max_scenes) + "), none unused for scene.evict_idle_ms (" +
                             std::to_string(config_.evict_idle_ms) + " ms); retry later");
  scenes_.erase(victim);
  ++evicted_;
}

std::shared_ptr<const SceneData> SceneStore::find(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = scenes_.find(id);
  if (it == scenes_.end()) return nullptr;
  it->second.last_used = std::chrono::steady_clock::now();
  return it->second.scene;
}

std::uint64_t SceneStore::evicted() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return evicted_;
}

std::size_t SceneStore::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return scenes_.size();
}

}  // namespace insightmap::server
