// insightmap-ros2: a ROS 2 robot's topics <-> insightmapd (docs/ros2.md).
//
// The bridge is a client of insightmapd like insightmap-robot: its steps are observe_act calls of
// clients::Client, so they run through the server's sessions and scheduler exactly as the native
// API's. On its own DDS participant it reads and writes ROS 2 topics (rt/<ns>/..., types
// pkg::msg::dds_::Name_, no ROS 2 install needed):
//
//   in : colour Image (rgb8 | bgr8), depth Image (16UC1 mm | 32FC1 m), CameraInfo, Odometry or
//        PoseStamped (the pose of base_link in the odom/map frame), String instruction
//   out: String action (the server's action text), String status (session opened / closed),
//        optionally Twist, optionally the local map Image
//
// One thread (the caller of run()) owns the Client and does every step; DDS listener threads only
// queue samples (bounded) under a mutex. State per instruction:
//   NO_SESSION --instruction (CameraInfo known)--> SESSION --paired frame--> observe_act --> SESSION
//   SESSION --new instruction--> close, open a new one;  --empty instruction--> close, NO_SESSION
// Pairing: a colour image is paired with the depth image and the pose nearest its header.stamp,
// each within sync_tolerance; a step fires on the newest paired colour stamp newer than the last one
// stepped (older unpaired ones are skipped), at most rate_hz per second when rate_hz > 0.
// Bad input (unknown encoding, step/size mismatch, missing CameraInfo, stale pose, server errors)
// is one log line naming the value (the same problem again within 5 s is counted, not logged), and
// never ends the bridge.
#pragma once

#include "insightmap/clients/client.hpp"
#include "insightmap/clients/ros2.hpp"

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

namespace insightmap::clients::ros2 {

struct BridgeConfig {
  std::string ns = "/";                 // ROS namespace of every relative topic name below
  std::string colour_topic = "camera/color/image_raw";
  std::string depth_topic = "camera/aligned_depth_to_color/image_raw";  // registered to the colour camera
  std::string camera_info_topic = "camera/color/camera_info";
  std::string pose_source = "odometry";  // odometry (nav_msgs/Odometry) | pose (geometry_msgs/PoseStamped)
  std::string odometry_topic = "odom";
  std::string pose_topic = "pose";
  std::string instruction_topic = "insightmap/instruction";
  std::string action_topic = "insightmap/action";
  std::string twist_topic = "cmd_vel";
  std::string map_topic = "insightmap/map";
  std::string status_topic = "insightmap/status";  // std_msgs/String: "session <id> opened ..." / "... closed ..."
  int ros_domain = 0;                    // ROS_DOMAIN_ID of the robot's topics
  std::string ros_qos = "ros2";          // participant: "ros2" (stock transports) | "localhost" (tests)
  CameraMount mount;                     // camera link in base_link
  double sync_tolerance_s = 0.05;        // |stamp(depth or pose) - stamp(colour)| allowed
  double pair_wait_s = 1.0;              // an unpaired colour image is given up after this (wall time)
  double rate_hz = 0.0;                  // max steps per second; 0 = on every new paired frame
  std::string encoding = "raw";          // colour to the server: raw | png | jpeg (depth: raw float32)
  bool publish_twist = false;
  double twist_speed = 0.25;             // m/s of the Twist for a forward action
  double twist_turn_rate = 0.5;          // rad/s of the Twist for a turn
  bool publish_map = false;              // ask for the local map (SessionOptions.return_map), publish it
  std::int64_t max_steps = 0;            // bounded mode: exit after this many steps (0 = no limit)
  double exit_after_idle_s = 0.0;        // bounded mode: exit after this long without any input (0 = never)
  void validate() const;                 // throws std::invalid_argument naming the field and value
};

// What the bridge did (also printed by insightmap-ros2 on exit).
struct BridgeStats {
  std::int64_t steps = 0, sessions = 0;
  std::int64_t skipped = 0;              // paired frames not stepped (a newer one was, or rate limit)
  std::int64_t dropped = 0;              // colour images given up (unpaired, bad input, no session)
  std::int64_t errors = 0;               // server errors and timeouts of steps
};

using LogFn = std::function<void(const std::string&)>;

class Bridge {
 public:
  // `client` must be connected to a READY server. Creates the ROS 2 participant, readers and
  // writers (throws protocol::DdsError with context).
  Bridge(Client& client, BridgeConfig config, LogFn log);
  ~Bridge();
  Bridge(const Bridge&) = delete;
  Bridge& operator=(const Bridge&) = delete;

  // Runs until `stop` is set, or a bounded-mode limit is reached; closes the open session.
  void run(const std::atomic<bool>& stop);
  const BridgeStats& stats() const { return stats_; }
  // The DDS topic names in use (for logs and docs).
  std::string topics_summary() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  BridgeStats stats_;
};

}  // namespace insightmap::clients::ros2
