// insightmap-ros2: bridges a ROS 2 robot's camera, pose and instruction topics to insightmapd and
// publishes the actions back (docs/ros2.md). A client of the server like insightmap-robot.
#include "insightmap/clients/ros2_bridge.hpp"

#include <CLI/CLI.hpp>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <iostream>

namespace {

std::atomic<bool> g_stop{false};
// Only sets the flag (async-signal-safe for a lock-free atomic); the bridge loop sees it within 50 ms.
extern "C" void on_signal(int) { g_stop.store(true); }

Eigen::Vector3d parse_triple(const std::string& text, const std::string& option) {
  Eigen::Vector3d v;
  char tail = 0;
  if (std::sscanf(text.c_str(), "%lf,%lf,%lf%c", &v.x(), &v.y(), &v.z(), &tail) != 3 || !v.allFinite())
    throw std::invalid_argument(option + ": '" + text + "' is not three finite numbers 'a,b,c'");
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  namespace ic = insightmap::clients;
  namespace r2 = insightmap::clients::ros2;
  CLI::App app{"insightmap-ros2: ROS 2 topics (camera, pose, instruction) <-> insightmapd; publishes actions"};
  ic::ClientOptions co;
  co.name = "ros2-bridge";
  r2::BridgeConfig cfg;
  std::string camera_xyz = "0,0,0", camera_rpy = "0,0,0";
  int timeout_ms = 30000, discovery_ms = 30000;
  app.add_option("--domain", co.domain, "DDS domain of insightmapd")->check(CLI::Range(0, 232));
  app.add_option("--qos", co.qos, "QoS set towards insightmapd: localhost | robot_wifi");
  app.add_option("--security-dir", co.security_dir, "DDS Security identity folder towards insightmapd (docs/security.md)");
  app.add_option("--timeout-ms", timeout_ms, "per-attempt reply timeout of the server")->check(CLI::PositiveNumber);
  app.add_option("--discovery-ms", discovery_ms, "how long to wait for a server")->check(CLI::PositiveNumber);
  app.add_option("--ros-domain", cfg.ros_domain, "ROS_DOMAIN_ID of the robot's topics")->check(CLI::Range(0, 232));
  app.add_option("--ros-qos", cfg.ros_qos, "participant for the ROS 2 topics: ros2 (stock transports) | localhost");
  app.add_option("--namespace", cfg.ns, "ROS namespace of the relative topic names (e.g. /robot1)");
  app.add_option("--colour-topic", cfg.colour_topic, "sensor_msgs/Image rgb8 | bgr8");
  app.add_option("--depth-topic", cfg.depth_topic, "sensor_msgs/Image 16UC1 (mm) | 32FC1 (m), registered to colour");
  app.add_option("--camera-info-topic", cfg.camera_info_topic, "sensor_msgs/CameraInfo of the colour camera");
  app.add_option("--pose-source", cfg.pose_source, "odometry (nav_msgs/Odometry) | pose (geometry_msgs/PoseStamped)");
  app.add_option("--odometry-topic", cfg.odometry_topic, "nav_msgs/Odometry: base_link in odom");
  app.add_option("--pose-topic", cfg.pose_topic, "geometry_msgs/PoseStamped: base_link in the world frame");
  app.add_option("--instruction-topic", cfg.instruction_topic, "std_msgs/String: a new instruction opens a new session");
  app.add_option("--action-topic", cfg.action_topic, "std_msgs/String published per step: the action text");
  app.add_option("--twist-topic", cfg.twist_topic, "geometry_msgs/Twist (with --publish-twist)");
  app.add_option("--map-topic", cfg.map_topic, "sensor_msgs/Image rgb8 local map (with --publish-map)");
  app.add_option("--status-topic", cfg.status_topic, "std_msgs/String: session opened / closed");
  app.add_option("--camera-xyz", camera_xyz, "camera link position in base_link, metres 'x,y,z'");
  app.add_option("--camera-rpy", camera_rpy, "camera link roll,pitch,yaw in base_link, radians");
  double sync_ms = cfg.sync_tolerance_s * 1000.0, pair_wait_ms = cfg.pair_wait_s * 1000.0;
  app.add_option("--sync-tolerance-ms", sync_ms, "max |stamp difference| of depth and pose to colour (ms)");
  app.add_option("--pair-wait-ms", pair_wait_ms, "give up an unpaired colour image after this (ms)");
  app.add_option("--rate", cfg.rate_hz, "max steps per second (0 = on every new paired frame)");
  app.add_option("--encoding", cfg.encoding, "colour encoding towards the server: raw | png | jpeg");
  app.add_flag("--publish-twist", cfg.publish_twist, "also publish a geometry_msgs/Twist per step");
  app.add_option("--twist-speed", cfg.twist_speed, "Twist linear.x for a forward action (m/s)");
  app.add_option("--twist-turn-rate", cfg.twist_turn_rate, "Twist |angular.z| for a turn (rad/s)");
  app.add_flag("--publish-map", cfg.publish_map, "ask the server for the local map and publish it");
  app.add_option("--max-steps", cfg.max_steps, "bounded mode: exit after this many steps");
  app.add_option("--exit-after-idle", cfg.exit_after_idle_s, "bounded mode: exit after this many seconds without input");
  CLI11_PARSE(app, argc, argv);
  auto log = [](const std::string& line) {
    std::fprintf(stderr, "insightmap-ros2: %s\n", line.c_str());
    std::fflush(stderr);
  };
  try {
    cfg.mount.xyz = parse_triple(camera_xyz, "camera-xyz");
    cfg.mount.rpy = parse_triple(camera_rpy, "camera-rpy");
    cfg.sync_tolerance_s = sync_ms / 1000.0;
    cfg.pair_wait_s = pair_wait_ms / 1000.0;
    cfg.validate();
    co.timeout = std::chrono::milliseconds(timeout_ms);
    co.discovery_timeout = std::chrono::milliseconds(discovery_ms);
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    ic::Client client(co);
    const auto& info = client.connect();
    client.wait_ready(std::chrono::milliseconds(discovery_ms) + std::chrono::seconds(120));  // model loading
    log("server " + info.server_version + ", model " + info.model.name());
    r2::Bridge bridge(client, cfg, log);
    log("ready; " + bridge.topics_summary());
    bridge.run(g_stop);
    const auto& s = bridge.stats();
    log("done: " + std::to_string(s.steps) + " steps, " + std::to_string(s.sessions) + " sessions, " +
        std::to_string(s.skipped) + " frames skipped, " + std::to_string(s.dropped) + " dropped, " +
        std::to_string(s.errors) + " errors");
  } catch (const std::exception& e) {
    std::cerr << "insightmap-ros2: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
