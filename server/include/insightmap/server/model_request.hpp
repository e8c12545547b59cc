// Native (non-wire) description of one model request, as the endpoints build it from validated
// wire types and the session / scene state. Nothing here is a DDS type: the scheduler and the
// engine never see the wire.
#pragma once

#include "insightmap/tasks/layout.hpp"

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace insightmap::server {

using Clock = std::chrono::steady_clock;

enum class Task { nav, qa, sqa, ground, imagine };
const char* task_name(Task t);  // "nav", "qa", "sqa", "ground", "imagine"

enum class Priority { interactive = 0, batch = 1 };  // interactive is always served first
constexpr int kNumPriorities = 2;

// (client id, sequence number): names one request; replies carry it back.
struct RequestKey {
  std::string client;
  std::uint64_t seq = 0;
  bool operator==(const RequestKey&) const = default;
  std::string str() const { return client + "#" + std::to_string(seq); }
};

struct PinholeCamera {
  int width = 0, height = 0;
  float fx = 0, fy = 0, cx = 0, cy = 0;
};

// One labelled view (history view of a session, or a selected view of a scene).
struct View {
  cv::Mat rgb;                  // CV_8UC3 RGB
  int label = 0;                // location number drawn on the map (>= 1)
  Eigen::Isometry3f T_world_cam = Eigen::Isometry3f::Identity();
  PinholeCamera camera;
  float yaw = 0.0f;             // radians about world +z of the camera's forward axis
};

// A scene: built once (upload or named), immutable afterwards, shared by every question on it.
struct SceneData {
  std::string id;
  std::vector<View> views;      // selected views in selection order; label = index + 1
  cv::Mat map_rgb;              // full-scene top-down map numbered with every view (== qa.map.rgb)
  // What the model is fed, as the corpus' examples hold it (data::build_scene_views, data::scene_map):
  // QA / situated QA see every view and the map numbered with all of them; grounding sees the first
  // grounding views (ground.views, views' prefix) and the map numbered with those only.
  tasks::SceneInput qa, ground;
  std::size_t input_views = 0;  // views the client uploaded / the scene offered
};

// What a navigation step sees: a copy of the session's memory at the time of the request.
struct NavSnapshot {
  std::string session_id;
  std::string instruction;
  std::uint32_t step = 0;
  std::vector<View> history;    // labelled history views, temporal order
  cv::Mat current_rgb;          // o_t
  cv::Mat map_rgb;              // m_t (local map)
  Eigen::Isometry3f T_world_cam = Eigen::Isometry3f::Identity();
};

struct BoxWorld {
  Eigen::Vector3f center = Eigen::Vector3f::Zero();  // metres, world
  Eigen::Vector3f size = Eigen::Vector3f::Zero();
};

struct ModelRequest {
  Task task = Task::qa;
  std::string text;             // instruction (nav), question (qa/sqa), description (ground), action (imagine)
  std::string situation;        // sqa
  std::shared_ptr<const SceneData> scene;   // qa / sqa / ground
  std::shared_ptr<const NavSnapshot> nav;   // nav / imagine
  std::vector<BoxWorld> proposals;          // ground
  bool want_map = false;        // imagine always; ground on request
};

// What the engine produced for a finished request, parsed by the tasks code.
struct ModelResult {
  std::string text;             // raw generated text
  // nav
  int action = 4;               // wire ActionType: 0 stop, 1 forward, 2 left, 3 right, 4 unparsed
  float amount = 0.0f;          // metres or radians
  // ground
  bool box_ok = false;
  int frame_index = 0;          // index into scene views
  Eigen::Vector3f box_cam_center = Eigen::Vector3f::Zero(), box_cam_size = Eigen::Vector3f::Zero();
  BoxWorld box_world;
  bool refined = false;
  int proposal_index = -1;
  BoxWorld refined_world;
  cv::Mat map_rgb;              // imagine: m_{t+1}; ground: target-annotated map
};

}  // namespace insightmap::server
