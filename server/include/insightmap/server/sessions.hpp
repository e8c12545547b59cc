// Per-robot navigation sessions and uploaded / named scenes.
//
// A NavSession is the robot's spatial memory, a tasks::NavMemory (tasks/nav_memory.hpp) with the
// corpus' settings (data::nav_map_style, data::corpus_tsdf_config, the corpus history sampler): every
// frame is one macro state, fused into its TSDF and appended to the trajectory; an act sees
// NavMemory::input() -- H_t sampled with tasks::sample_history (labels 1..n), o_t, and m_t drawn
// through tasks::map_bridge with exactly H_t's numbers -- i.e. the inputs the model trained on. Frames arrive on endpoint threads;
// each session serialises its own updates with its mutex, and snapshot() hands the scheduler an
// immutable copy so the model never reads memory that is being written.
//
// Sessions outlive a client's DDS connection: a client that reconnects re-opens with
// resume_session_id and carries on. Idle sessions (no request for idle_timeout) are expired.
#pragma once

#include "insightmap/server/model_request.hpp"
#include "insightmap/data/static_tasks.hpp"
#include "insightmap/tasks/config.hpp"
#include "insightmap/tasks/context.hpp"

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace insightmap::tasks {
class NavMemory;
}

namespace insightmap::server {

struct SessionConfig {
  std::size_t max_sessions = 64;
  // max_steps and idle_timeout_ms are the defaults of a session that asks for 0 and the most a
  // session may ask for (open_session.options.* above them is INVALID_ARGUMENT).
  int idle_timeout_ms = 300000;
  // Defaults are the corpus' (data::NavConfig); change them only with a checkpoint trained so.
  std::size_t max_history_views = 10;   // H_t size (tasks::sample_history), TaskConfig::max_history_views
  float history_gamma = 2.0f;           // history sampler's recency exponent (data::NavConfig)
  int view_px = 64;                     // history views are resized to this square side
  int map_px = 64;                      // local map side (pixels)
  float map_extent_m = 16.0f;           // local map side (metres)
  float voxel_size = 0.08f;             // TSDF voxel (metres)
  float floor_z = 0.0f;                 // world z of the floor the robot drives on
  std::size_t max_steps = 500;
  // Markers drawn on the local map (paper Table 3: blank / unnumbered / full); must be the variant
  // the checkpoint was trained with (apply_checkpoint_corpus sets it from corpus.json).
  tasks::MapVariant map_variant = tasks::MapVariant::full;
  void validate() const;  // throws std::invalid_argument naming the field
};

struct FrameInput {
  std::uint32_t step = 0;
  cv::Mat rgb;                      // CV_8UC3 RGB
  cv::Mat depth_m;                  // CV_32FC1 metres
  Eigen::Isometry3f T_world_cam = Eigen::Isometry3f::Identity();
  std::uint64_t timestamp_ns = 0;
};

class NavSession {
 public:
  NavSession(std::string id, std::string instruction, const PinholeCamera& camera, const SessionConfig& config,
             std::size_t max_steps, int idle_timeout_ms, bool return_map, std::string owner = {});
  ~NavSession();

  const std::string& id() const { return id_; }
  // The authenticated identity that opened it ("" on the open domain: no owner). Never changes.
  const std::string& owner() const { return owner_; }
  bool return_map() const { return return_map_; }
  int idle_timeout_ms() const { return idle_timeout_ms_; }

  // Fuses the frame into the memory. The frame must match the camera size (else FieldError-like
  // std::invalid_argument naming "frame.rgb.width"), its step must be greater than the last one
  // (a stale frame is an argument error: "frame.step"). Returns milliseconds spent.
  double observe(const FrameInput& frame);
  // The memory as the model should see it now (copy). Throws std::invalid_argument when no frame
  // was observed yet ("act before any observe").
  std::shared_ptr<const NavSnapshot> snapshot() const;
  cv::Mat local_map() const;  // last rendered local map (empty before the first frame)

  std::uint32_t steps() const;           // frames fused
  std::uint32_t last_step() const;
  std::size_t history_views() const;
  void touch();
  Clock::time_point last_active() const;

 private:
  std::string id_, instruction_, owner_;
  PinholeCamera camera_;
  SessionConfig config_;
  std::size_t max_steps_;
  int idle_timeout_ms_;
  bool return_map_;
  mutable std::mutex mutex_;
  std::unique_ptr<tasks::NavMemory> memory_;
  Eigen::Isometry3f last_T_world_cam_ = Eigen::Isometry3f::Identity();
  cv::Mat map_rgb_;             // m_t of the last frame
  std::uint32_t steps_ = 0;
  std::int64_t last_step_ = -1;
  Clock::time_point last_active_ = Clock::now();
};

class SessionStore {
 public:
  explicit SessionStore(const SessionConfig& config);
  // Throws std::runtime_error("too many sessions ...") when full (the endpoint answers REJECTED).
  // owner: the identity the session belongs to (NavSession::owner).
  std::shared_ptr<NavSession> open(const std::string& instruction, const PinholeCamera& camera, std::size_t max_steps,
                                   int idle_timeout_ms, bool return_map, const std::string& owner = {});
  std::shared_ptr<NavSession> find(const std::string& id) const;  // nullptr when unknown / expired
  bool close(const std::string& id);
  std::size_t expire_idle();  // returns how many were dropped
  std::size_t size() const;
  const SessionConfig& config() const { return config_; }
  // Session ids are "nav-<boot id>-<128 random bits>", both hex from the OS's random source: not
  // guessable, and an id from before a restart is told apart from a closed or expired one.
  const std::string& boot_id() const { return boot_id_; }
  // True when `id` was issued by an earlier run of the server (another boot id).
  bool from_earlier_boot(const std::string& id) const;

 private:
  SessionConfig config_;
  std::string boot_id_;
  mutable std::mutex mutex_;
  std::map<std::string, std::shared_ptr<NavSession>> sessions_;
};

// Scene views as uploaded (decoded, validated).
struct SceneViewInput {
  cv::Mat rgb, depth_m;
  Eigen::Isometry3f T_world_cam = Eigen::Isometry3f::Identity();
  PinholeCamera camera;
};

struct SceneConfig {
  // At max_scenes an upload evicts the least recently used scene that no request holds and that
  // has been idle (no find) for at least evict_idle_ms; with none such it is REJECTED before any
  // fusion work. A client whose scene was evicted gets NOT_FOUND and uploads it again.
  std::size_t max_scenes = 32;
  int evict_idle_ms = 60000;
  // The scene builder's settings (data::build_scene_views, shared with the corpus); a checkpoint's
  // corpus.json replaces them at start-up (apply_checkpoint_corpus), so served scenes are built as
  // the training scenes were.
  std::size_t max_views = 24;        // data::StaticConfig::qa_views: views chosen for QA / situated QA
  std::size_t grounding_views = 16;  // data::StaticConfig::grounding_views: the first of them for grounding
  std::size_t max_upload_views = 64; // views one upload_scene may carry (handshake: max_scene_views)
  std::size_t max_proposals = 256;   // ground.proposals_world entries one request may carry
  int view_px = 64;                  // data::StaticConfig::view_px
  int map_px = 64;                   // data::StaticConfig::map_px
  float voxel_size = 0.08f;          // data::StaticConfig::voxel_size
  float floor_z = 0.0f;              // world z of the floor of uploaded scenes (the map's slice)
  tasks::MapVariant map_variant = tasks::MapVariant::full;  // data::StaticConfig::map_variant
  // The other corpus static settings: coverage (coverage_voxel / stride / range) and, for named
  // scenes, the candidate views (spacing, yaws, render_px, hfov_deg). Fields above win over theirs.
  data::StaticConfig corpus;
  data::StaticConfig statics() const;  // `corpus` with the fields above
  void validate() const;
};

class SceneStore {
 public:
  explicit SceneStore(const SceneConfig& config);
  // Builds the scene once with the corpus' scene builder (data::build_scene_views: greedy max
  // coverage of the views' depth with the coverage stop, at most max_views; the chosen views fused
  // into a TSDF) and its maps (data::scene_map, map_variant): every view numbered for QA / situated
  // QA, the first grounding_views for grounding. Throws std::invalid_argument naming the bad view.
  std::shared_ptr<const SceneData> add(std::vector<SceneViewInput> views);
  // "procedural:<seed>": the corpus' generated apartment and its candidate views rendered as the
  // corpus renders them (data::render_candidate_frames), then built as add() builds an upload, on the
  // navigation grid's floor (needs the spatial simulator; throws std::invalid_argument naming the
  // name otherwise).
  std::shared_ptr<const SceneData> add_named(const std::string& name);
  // The scene, or nullptr; a hit counts as a use (it restarts the scene's idle time).
  std::shared_ptr<const SceneData> find(const std::string& id) const;
  std::size_t size() const;
  std::uint64_t evicted() const;  // scenes evicted since start
  const SceneConfig& config() const { return config_; }

 private:
  struct Entry {
    std::shared_ptr<const SceneData> scene;
    std::chrono::steady_clock::time_point last_used;
  };
  std::shared_ptr<const SceneData> build(const std::vector<data::SceneFrame>& frames, float floor_z);
  std::shared_ptr<const SceneData> insert(std::shared_ptr<SceneData> scene);
  // With mutex_ held: returns when a scene fits (evicting one if needed); throws std::runtime_error
  // (the server answers REJECTED) when the store is full of scenes in use or recently used.
  void make_room_locked();
  // The same, taking the lock: called before any fusion or rendering work, so a full store of
  // scenes in use answers at once.
  void ensure_room();
  SceneConfig config_;
  mutable std::mutex mutex_;
  mutable std::map<std::string, Entry> scenes_;
  std::uint64_t next_ = 1;
  std::uint64_t evicted_ = 0;
};

// The context of a scene request (qa / sqa / ground): the scene's inputs for its task (SceneData::qa
// or ::ground, exactly as the corpus' examples hold them) through tasks::layout_qa /
// layout_situated_qa / layout_grounding. The BAGEL engine lays out scene requests only with this.
// Throws std::invalid_argument (a request without a scene, or a scene the layout refuses).
tasks::Context scene_request_context(const ModelRequest& request, const tasks::TaskConfig& task);

}  // namespace insightmap::server
