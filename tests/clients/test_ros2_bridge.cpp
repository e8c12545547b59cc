// A simulated robot that speaks only ROS 2 topics drives episodes through insightmap-ros2 and
// insightmapd, and gets the native robot client's metrics on the same episodes.
//
// Processes: insightmapd-testengine (DDS domain 190; its navigation reply at frame step t is
// "turn left 30 degrees" when t % 4 == 3, else "move forward 50 cm"), insightmap-ros2 (server
// domain 190, ROS topics on domain 191 under /robot1), and this test. The ROS side publishes with
// types generated from protocol/ros2/*.idl under the ROS 2 names (rt/robot1/..., pkg::msg::dds_::
// Name_): per macro step the simulator's RGB-D frame as sensor_msgs/Image (episode 1: rgb8 + 32FC1
// metres; episode 2: bgr8 + 16UC1 millimetres), CameraInfo, and the base_link pose as
// nav_msgs/Odometry (derived from the simulator's camera pose through the camera mount the bridge
// is given, --camera-xyz 0.1,0,1.2, so the bridge must undo it); it reads the action back from
// std_msgs/String and steps the simulator with it. Then bad input (CameraInfo with k = 0, an unknown
// encoding, a stale pose, a size mismatch, a best-effort odometry writer): each gets its log line
// and the bridge goes on serving.
#include "insightmap/clients/robot.hpp"
#include "insightmap/clients/ros2.hpp"
#include "insightmap/protocol/dds.hpp"
#include "insightmap/ros2/geometry_msgsPubSubTypes.h"
#include "insightmap/ros2/nav_msgsPubSubTypes.h"
#include "insightmap/ros2/sensor_msgsPubSubTypes.h"
#include "insightmap/ros2/std_msgsPubSubTypes.h"
#include "insightmap/tasks/actions.hpp"
#include "robot_support.hpp"
#include "support.hpp"

#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <gtest/gtest.h>

#include <condition_variable>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>

namespace ic = insightmap::clients;
namespace ie = insightmap::eval;
namespace r2 = insightmap::clients::ros2;
namespace fdds = eprosima::fastdds::dds;

namespace {

constexpr int kServerDomain = 190;
constexpr int kRosDomain = 191;

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::size_t count_of(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

// Waits until `file` holds `n` occurrences of `what` (the bridge's log is the test's view of it).
bool wait_log(const std::string& file, const std::string& what, std::size_t n, std::chrono::seconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (count_of(read_file(file), what) >= n) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

template <typename Msg>
class Inbox : public fdds::DataReaderListener {
 public:
  void on_data_available(fdds::DataReader* reader) override {
    Msg m;
    fdds::SampleInfo info;
    while (reader->take_next_sample(&m, &info) == eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK)
      if (info.valid_data) {
        std::lock_guard<std::mutex> lock(mutex_);
        q_.push_back(m);
        cv_.notify_all();
      }
  }
  std::optional<Msg> pop(std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (!cv_.wait_for(lock, timeout, [&] { return !q_.empty(); })) return std::nullopt;
    Msg m = q_.front();
    q_.pop_front();
    return m;
  }
  std::size_t size() {
    std::lock_guard<std::mutex> lock(mutex_);
    return q_.size();
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<Msg> q_;
};

bool wait_matched(fdds::DataReader* r, std::chrono::seconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    fdds::SubscriptionMatchedStatus st;
    r->get_subscription_matched_status(st);
    if (st.current_count >= 1) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

// The robot's ROS 2 side: topics under `ns` on domain `domain`, the pose as nav_msgs/Odometry on
// <ns>/odom or geometry_msgs/PoseStamped on <ns>/pose.
struct RosRobot {
  std::string ns;  // "rt/robot1"
  bool pose_stamped = false;
  r2::CameraMount mount;
  std::unique_ptr<insightmap::protocol::Participant> p;
  fdds::DataWriter *colour = nullptr, *depth = nullptr, *info = nullptr, *odom = nullptr, *pose = nullptr,
                   *instruction = nullptr;
  Inbox<std_msgs::msg::String> actions;
  Inbox<geometry_msgs::msg::Twist> twists;
  Inbox<sensor_msgs::msg::Image> maps;
  Inbox<std_msgs::msg::String> status;
  fdds::DataReader *action_reader = nullptr, *twist_reader = nullptr, *map_reader = nullptr,
                   *status_reader = nullptr;
  std::int64_t stamp = 1000LL * 1000000000LL;  // ns; strictly increasing over the whole test

  explicit RosRobot(std::string dds_ns = "rt/robot1", int domain = kRosDomain, bool use_pose_stamped = false)
      : ns(std::move(dds_ns)), pose_stamped(use_pose_stamped) {
    mount.xyz = Eigen::Vector3d(0.1, 0.0, 1.2);
    namespace ip = insightmap::protocol;
    ip::load_profiles(ip::qos_profile_path("ros2"));
    p = std::make_unique<ip::Participant>(ip::qos_profile_path("localhost"), "insightmap_localhost", domain);
    const fdds::TypeSupport image(new sensor_msgs::msg::ImagePubSubType()), text(new std_msgs::msg::StringPubSubType());
    colour = p->writer(p->topic(ns + "/camera/color/image_raw", image), "ros2_sensor_data_writer");
    depth = p->writer(p->topic(ns + "/camera/aligned_depth_to_color/image_raw", image), "ros2_sensor_data_writer");
    info = p->writer(p->topic(ns + "/camera/color/camera_info",
                              fdds::TypeSupport(new sensor_msgs::msg::CameraInfoPubSubType())),
                     "ros2_default_writer");
    if (pose_stamped)
      pose = p->writer(p->topic(ns + "/pose", fdds::TypeSupport(new geometry_msgs::msg::PoseStampedPubSubType())),
                       "ros2_default_writer");
    else
      odom = p->writer(p->topic(ns + "/odom", fdds::TypeSupport(new nav_msgs::msg::OdometryPubSubType())),
                       "ros2_default_writer");
    instruction = p->writer(p->topic(ns + "/insightmap/instruction", text), "ros2_default_writer");
    action_reader = p->reader(p->topic(ns + "/insightmap/action", text), "ros2_default_reader", &actions);
    map_reader = p->reader(p->topic(ns + "/insightmap/map", image), "ros2_sensor_data_reader", &maps);
    status_reader = p->reader(p->topic(ns + "/insightmap/status", text), "ros2_default_reader", &status);
    twist_reader = p->reader(p->topic(ns + "/cmd_vel", fdds::TypeSupport(new geometry_msgs::msg::TwistPubSubType())),
                             "ros2_default_reader", &twists);
  }

  // True once the bridge's readers and writers matched ours (the Twist writer only with --publish-twist).
  bool wait_bridge(std::chrono::seconds timeout, bool twist = true) {
    for (auto* w : {colour, depth, info, pose_stamped ? pose : odom, instruction})
      if (!insightmap::protocol::wait_for_readers(w, 1, timeout)) return false;
    return wait_matched(action_reader, timeout) && wait_matched(status_reader, timeout) &&
           (!twist || wait_matched(twist_reader, timeout));
  }

  void say(const std::string& s) {
    std_msgs::msg::String m;
    m.data(s);
    instruction->write(&m);
  }

  void publish_info(const insightmap::spatial::CameraIntrinsics& k, double fx_override = -1) {
    sensor_msgs::msg::CameraInfo ci;
    ci.header().stamp(r2::stamp_from_ns(stamp));
    ci.header().frame_id("camera_color_optical_frame");
    ci.width(static_cast<std::uint32_t>(k.width));
    ci.height(static_cast<std::uint32_t>(k.height));
    ci.distortion_model("plumb_bob");
    ci.d({0, 0, 0, 0, 0});
    const double fx = fx_override >= 0 ? fx_override : k.fx;
    const double fy = fx_override >= 0 ? fx_override : k.fy;
    ci.k({fx, 0, k.cx, 0, fy, k.cy, 0, 0, 1});
    ci.r({1, 0, 0, 0, 1, 0, 0, 0, 1});
    ci.p({fx, 0, k.cx, 0, 0, fy, k.cy, 0, 0, 0, 1, 0});
    info->write(&ci);
  }

  // Colour as rgb8 or bgr8, depth as 32FC1 (m) or 16UC1 (mm), the base pose as Odometry, all with
  // one stamp; the pose's stamp is offset by `pose_offset_ns` (stale-pose check).
  void publish_frame(const cv::Mat& rgb, const cv::Mat& depth_m, const Eigen::Isometry3f& T_world_cam, bool bgr_mm,
                     std::int64_t pose_offset_ns = 0, const std::string& colour_encoding = "") {
    stamp += 100000000;  // 10 Hz
    const auto t = r2::stamp_from_ns(stamp);
    const Eigen::Isometry3d T_world_base = T_world_cam.cast<double>() * r2::T_base_cam(mount).inverse();
    if (pose_stamped) {
      geometry_msgs::msg::PoseStamped ps;
      ps.header().stamp(r2::stamp_from_ns(stamp + pose_offset_ns));
      ps.header().frame_id("map");
      ps.pose(r2::pose_to_ros(T_world_base));
      pose->write(&ps);
    } else {
      nav_msgs::msg::Odometry o;
      o.header().stamp(r2::stamp_from_ns(stamp + pose_offset_ns));
      o.header().frame_id("odom");
      o.child_frame_id("base_link");
      o.pose().pose(r2::pose_to_ros(T_world_base));
      odom->write(&o);
    }

    sensor_msgs::msg::Image d;
    d.header().stamp(t);
    d.header().frame_id("camera_color_optical_frame");
    d.width(static_cast<std::uint32_t>(depth_m.cols));
    d.height(static_cast<std::uint32_t>(depth_m.rows));
    d.is_bigendian(0);
    if (bgr_mm) {
      d.encoding("16UC1");
      d.step(d.width() * 2);
      d.data().resize(static_cast<std::size_t>(d.step()) * d.height());
      for (int y = 0; y < depth_m.rows; ++y)
        for (int x = 0; x < depth_m.cols; ++x) {
          const auto mm = static_cast<std::uint16_t>(std::lround(depth_m.at<float>(y, x) * 1000.0f));
          std::memcpy(d.data().data() + static_cast<std::size_t>(y) * d.step() + 2 * static_cast<std::size_t>(x), &mm, 2);
        }
    } else {
      d.encoding("32FC1");
      d.step(d.width() * 4);
      d.data().resize(static_cast<std::size_t>(d.step()) * d.height());
      for (int y = 0; y < depth_m.rows; ++y)
        std::memcpy(d.data().data() + static_cast<std::size_t>(y) * d.step(), depth_m.ptr<float>(y), d.step());
    }
    depth->write(&d);

    sensor_msgs::msg::Image c = r2::image_from_rgb(rgb, t, "camera_color_optical_frame");
    if (bgr_mm) {
      c.encoding("bgr8");
      for (std::size_t i = 0; i + 2 < c.data().size(); i += 3) std::swap(c.data()[i], c.data()[i + 2]);
    }
    if (!colour_encoding.empty()) c.encoding(colour_encoding);
    colour->write(&c);
  }
};

// The harness policy of a robot that speaks only ROS 2 topics to the bridge.
class RosNavPolicy : public ie::NavPolicy {
 public:
  RosNavPolicy(RosRobot& ros, std::string log_file, int width, int height)
      : ros_(ros), log_(std::move(log_file)), width_(width), height_(height) {}
  std::string name() const override { return "ros2"; }
  void begin_episode(const ie::BenchScene& scene, const insightmap::data::NavEpisode& episode, std::uint64_t) override {
    k_ = insightmap::spatial::CameraIntrinsics::from_hfov(width_, height_, scene.sim->config().hfov_deg);
    ++episodes_;
    ros_.publish_info(k_);
    ros_.say(episode.episode.instruction_text);
    // Frames published before the bridge took the instruction would go to the previous session.
    if (!wait_log(log_, "opened for instruction", static_cast<std::size_t>(episodes_), std::chrono::seconds(20)))
      throw std::runtime_error("the bridge did not open a session for episode " + std::to_string(episodes_));
  }
  ie::NavDecision act(const ie::NavStepInput& in) override {
    const auto& sim = *in.scene->sim;
    const Eigen::Isometry3f T = sim.T_world_cam();
    const insightmap::spatial::RgbdFrame obs = sim.renderer().render_one(T, k_);
    ros_.publish_info(k_);
    ros_.publish_frame(obs.rgb, obs.depth, T, /*bgr_mm=*/episodes_ % 2 == 0);
    const auto a = ros_.actions.pop(std::chrono::seconds(20));
    if (!a) throw std::runtime_error("no action on rt/robot1/insightmap/action for macro step " + std::to_string(in.macro_step));
    ++actions_;
    ie::NavDecision d;
    d.text = a->data();
    const auto p = insightmap::tasks::parse_macro_action(d.text, insightmap::tasks::macro_config_for(sim.config()));
    d.parse_ok = p.ok;
    d.action = p.ok ? p.action : insightmap::tasks::MacroAction{insightmap::spatial::Action::stop, 1};
    return d;
  }
  int actions() const { return actions_; }
  const insightmap::spatial::CameraIntrinsics& camera() const { return k_; }

 private:
  RosRobot& ros_;
  std::string log_;
  int width_, height_;
  int episodes_ = 0, actions_ = 0;
  insightmap::spatial::CameraIntrinsics k_;
};

}  // namespace

TEST(Ros2Bridge, RosRobotEpisodesEqualTheNativeRobotsAndBadInputIsLogged) {
  auto server = ic::test_support::start_server(kServerDomain);
  ic::ClientOptions co;
  co.domain = kServerDomain;
  co.name = "ros2-test-native";
  co.timeout = std::chrono::milliseconds(10000);
  ic::Client client(co);
  ic::test_support::wait_ready(client, *server);

  const std::string log = (std::filesystem::temp_directory_path() / "insightmap_ros2_bridge_test.log").string();
  std::filesystem::remove(log);
  ic::ChildProcess bridge(std::string(INSIGHTMAP_BIN_DIR) + "/insightmap-ros2",
                          {"--domain", std::to_string(kServerDomain), "--qos", "localhost", "--ros-domain",
                           std::to_string(kRosDomain), "--ros-qos", "localhost", "--namespace", "/robot1",
                           "--camera-xyz", "0.1,0,1.2", "--publish-twist", "--pair-wait-ms", "300",
                           "--exit-after-idle", "60", "--timeout-ms", "10000"},
                          log);
  RosRobot ros;
  ASSERT_TRUE(ros.wait_bridge(std::chrono::seconds(30))) << read_file(log);

  // The native robot (insightmap-robot's library) and the ROS 2 robot on the same episodes.
  const ic::RobotConfig cfg = ic::test_support::small_robot_config(ic::FrameEncoding::raw);
  const ic::RobotRun native = ic::run_robot(client, cfg);
  auto scenes = ic::make_robot_scenes(cfg.bench);
  RosNavPolicy policy(ros, log, cfg.width, cfg.height);
  const ic::RobotRun via_ros = ic::run_episodes(scenes, policy, cfg.bench);

  ASSERT_EQ(native.episodes.size(), 2u);
  ASSERT_EQ(via_ros.episodes.size(), 2u);
  int steps = 0;
  for (std::size_t i = 0; i < 2; ++i) {
    const auto& a = via_ros.episodes[i];
    const auto& b = native.episodes[i];
    EXPECT_EQ(a.episode_id, b.episode_id);
    EXPECT_EQ(a.macro_steps, b.macro_steps);
    EXPECT_EQ(a.parse_failures, 0);
    ASSERT_EQ(a.trace.positions.size(), b.trace.positions.size());
    EXPECT_GT(a.trace.positions.size(), 10u);
    for (std::size_t t = 0; t < a.trace.positions.size(); ++t) EXPECT_EQ(a.trace.positions[t], b.trace.positions[t]) << t;
    EXPECT_EQ(a.metrics.ne, b.metrics.ne);
    EXPECT_EQ(a.metrics.os, b.metrics.os);
    EXPECT_EQ(a.metrics.sr, b.metrics.sr);
    EXPECT_EQ(a.metrics.spl, b.metrics.spl);
    EXPECT_EQ(a.metrics.ndtw, b.metrics.ndtw);
    EXPECT_EQ(a.metrics.sdtw, b.metrics.sdtw);
    EXPECT_EQ(a.metrics.tl, b.metrics.tl);
    steps += a.macro_steps;
  }
  EXPECT_EQ(ic::format_nav_metrics(via_ros.mean), ic::format_nav_metrics(native.mean));
  EXPECT_EQ(policy.actions(), steps);  // one action per macro step, none lost or extra
  // One Twist per action (reliable, so they all arrive; give the last a moment).
  for (int i = 0; i < 250 && ros.twists.size() < static_cast<std::size_t>(steps); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_EQ(ros.twists.size(), static_cast<std::size_t>(steps));
  const auto first_twist = ros.twists.pop(std::chrono::milliseconds(100));
  ASSERT_TRUE(first_twist);
  EXPECT_EQ(first_twist->linear().x(), 0.25);  // step 0 is "move forward 50 cm"

  // ---- bad input: one log line each, and the bridge keeps serving ----
  const auto& k = policy.camera();
  insightmap::spatial::RgbdFrame obs;
  obs.rgb = cv::Mat(k.height, k.width, CV_8UC3, cv::Scalar(120, 90, 60));
  obs.depth = cv::Mat(k.height, k.width, CV_32FC1, cv::Scalar(2.0f));
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;  // looking along world +x, level
  T.translation() = Eigen::Vector3f(1.0f, 1.0f, 1.2f);

  ros.publish_info(k, /*fx_override=*/0.0);  // an uncalibrated camera: k all zeros
  ros.say("walk to the kitchen");
  EXPECT_TRUE(wait_log(log, "camera info: focal lengths k[0] = 0.000000", 1, std::chrono::seconds(10))) << read_file(log);
  ros.publish_info(k);  // a calibrated one: the waiting instruction opens its session
  EXPECT_TRUE(wait_log(log, "opened for instruction 'walk to the kitchen'", 1, std::chrono::seconds(10))) << read_file(log);

  ros.publish_frame(obs.rgb, obs.depth, T, false, 0, "mono8");
  EXPECT_TRUE(wait_log(log, "colour image: unknown encoding 'mono8'; known: rgb8, bgr8", 1, std::chrono::seconds(10)))
      << read_file(log);
  ros.publish_frame(obs.rgb, obs.depth, T, false, /*pose_offset_ns=*/-2000000000LL);
  EXPECT_TRUE(wait_log(log, "dropped: stale pose", 1, std::chrono::seconds(10))) << read_file(log);
  const cv::Mat small(obs.rgb, cv::Rect(0, 0, obs.rgb.cols / 2, obs.rgb.rows / 2));
  ros.publish_frame(small.clone(), obs.depth, T, false);
  EXPECT_TRUE(wait_log(log, "differs from colour image", 1, std::chrono::seconds(10))) << read_file(log);
  EXPECT_EQ(ros.actions.size(), 0u);  // none of those was stepped

  // A driver that publishes odometry best effort cannot match the reliable reader: logged.
  ros.p->writer(ros.p->topic("rt/robot1/odom", fdds::TypeSupport(new nav_msgs::msg::OdometryPubSubType())),
                "ros2_sensor_data_writer");
  EXPECT_TRUE(wait_log(log, "rt/robot1/odom: a writer offers QoS incompatible with this reader (policy id 11, RELIABILITY",
                       1, std::chrono::seconds(10)))
      << read_file(log);

  ros.publish_frame(obs.rgb, obs.depth, T, false);
  const auto a = ros.actions.pop(std::chrono::seconds(20));
  ASSERT_TRUE(a) << read_file(log);
  EXPECT_EQ(a->data(), "move forward 50 cm");  // step 0 of the new session

  EXPECT_EQ(bridge.stop(), 0) << read_file(log);
  const std::string out = read_file(log);
  EXPECT_NE(out.find("done: " + std::to_string(steps + 1) + " steps, 3 sessions"), std::string::npos) << out;
  EXPECT_EQ(server->stop(), 0);
}

TEST(Ros2Bridge, PoseStampedAtAConfiguredRateInBoundedMode) {
  // --pose-source pose, --rate 2, --max-steps 3: frames published at ~20 Hz are stepped at most
  // twice a second (the rest skipped), and the bridge exits by itself after 3 steps. --publish-map:
  // the session's local map comes back as an rgb8 Image.
  constexpr int kServer = 192, kRos = 193;
  auto server = ic::test_support::start_server(kServer);
  ic::ClientOptions co;
  co.domain = kServer;
  co.name = "ros2-test-rate";
  ic::Client client(co);
  ic::test_support::wait_ready(client, *server);

  const std::string log = (std::filesystem::temp_directory_path() / "insightmap_ros2_bridge_rate_test.log").string();
  std::filesystem::remove(log);
  ic::ChildProcess bridge(std::string(INSIGHTMAP_BIN_DIR) + "/insightmap-ros2",
                          {"--domain", std::to_string(kServer), "--qos", "localhost", "--ros-domain", std::to_string(kRos),
                           "--ros-qos", "localhost", "--namespace", "/robot2", "--pose-source", "pose", "--camera-xyz",
                           "0.1,0,1.2", "--rate", "2", "--max-steps", "3", "--exit-after-idle", "30", "--publish-map"},
                          log);
  RosRobot ros("rt/robot2", kRos, /*use_pose_stamped=*/true);
  ASSERT_TRUE(ros.wait_bridge(std::chrono::seconds(30), /*twist=*/false)) << read_file(log);

  const auto k = insightmap::spatial::CameraIntrinsics::from_hfov(64, 48, 90.0f);
  const cv::Mat rgb(k.height, k.width, CV_8UC3, cv::Scalar(30, 60, 90));
  const cv::Mat depth(k.height, k.width, CV_32FC1, cv::Scalar(1.5f));
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  T.translation() = Eigen::Vector3f(0.0f, 0.0f, 1.2f);
  ros.publish_info(k);
  ros.say("go to the door");
  // The robot's own way to know its session is open: the status topic.
  const auto opened = ros.status.pop(std::chrono::seconds(20));
  ASSERT_TRUE(opened) << read_file(log);
  EXPECT_NE(opened->data().find("opened for instruction 'go to the door'"), std::string::npos) << opened->data();

  int published = 0;
  std::vector<std::chrono::steady_clock::time_point> at;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (at.size() < 3 && std::chrono::steady_clock::now() < deadline) {
    ros.publish_frame(rgb, depth, T, false);
    ++published;
    while (ros.actions.pop(std::chrono::milliseconds(50))) at.push_back(std::chrono::steady_clock::now());
  }
  ASSERT_EQ(at.size(), 3u) << read_file(log);
  EXPECT_GT(published, 6);  // frames kept coming faster than the rate
  // 3 steps at <= 2 Hz start >= 1 s apart; the actions' arrival also carries the replies' latency
  // jitter, which on a loaded 2-core machine reaches ~100 ms: 0.75 s leaves room for it (without
  // the rate, 3 steps take 3 round trips, tens of ms).
  EXPECT_GE(std::chrono::duration<double>(at.back() - at.front()).count(), 0.75);
  EXPECT_EQ(bridge.wait(std::chrono::seconds(15)), 0) << read_file(log);
  const std::string out = read_file(log);
  EXPECT_NE(out.find("reached --max-steps 3"), std::string::npos) << out;
  EXPECT_NE(out.find("done: 3 steps, 1 sessions"), std::string::npos) << out;
  EXPECT_EQ(ros.actions.size(), 0u);  // nothing after the third
  const auto closed = ros.status.pop(std::chrono::seconds(5));
  ASSERT_TRUE(closed);
  EXPECT_NE(closed->data().find("closed after 3 steps"), std::string::npos) << closed->data();
  // Maps are best effort (sensor data), so at least one of the three, each a whole rgb8 image.
  EXPECT_GE(ros.maps.size(), 1u);
  while (auto m = ros.maps.pop(std::chrono::milliseconds(10))) {
    EXPECT_EQ(m->encoding(), "rgb8");
    EXPECT_GT(m->width(), 16u);
    EXPECT_EQ(m->data().size(), static_cast<std::size_t>(m->step()) * m->height());
  }
  EXPECT_EQ(server->stop(), 0);
}

TEST(Ros2Bridge, ShippedCheckpointEpisodeEqualsTheNativeRobot) {
  // The real model (models/insightmap-tiny served by insightmapd) on one episode: the bridge's
  // frames carry the native robot's --encoding raw bytes (rgb8, 32FC1) and its pose to float
  // precision (test_ros2_convert), so the model sees the same inputs and takes the same actions.
  // (A 16UC1 depth would be quantised to millimetres and is not expected to give equal episodes.)
  constexpr int kServer = 194, kRos = 195;
  const std::string ckpt = std::string(INSIGHTMAP_SOURCE_DIR) + "/models/insightmap-tiny";
  ic::ChildProcess server(std::string(INSIGHTMAP_BIN_DIR) + "/insightmapd",
                          ic::test_support::server_args(kServer, {"--checkpoint", ckpt}));
  ic::ClientOptions co;
  co.domain = kServer;
  co.name = "ros2-test-ckpt";
  co.timeout = std::chrono::milliseconds(30000);
  ic::Client client(co);
  ic::test_support::wait_ready(client, server);

  const std::string log = (std::filesystem::temp_directory_path() / "insightmap_ros2_bridge_ckpt_test.log").string();
  std::filesystem::remove(log);
  ic::ChildProcess bridge(std::string(INSIGHTMAP_BIN_DIR) + "/insightmap-ros2",
                          {"--domain", std::to_string(kServer), "--qos", "localhost", "--ros-domain", std::to_string(kRos),
                           "--ros-qos", "localhost", "--namespace", "/robot1", "--camera-xyz", "0.1,0,1.2",
                           "--exit-after-idle", "60", "--timeout-ms", "30000"},
                          log);
  RosRobot ros("rt/robot1", kRos);
  ASSERT_TRUE(ros.wait_bridge(std::chrono::seconds(30), /*twist=*/false)) << read_file(log);

  ic::RobotConfig cfg = ic::test_support::small_robot_config(ic::FrameEncoding::raw);
  cfg.bench.episodes = 1;
  ic::apply_checkpoint_nav_settings(ckpt, cfg.bench);  // the episodes insightmap-eval would draw
  const ic::RobotRun native = ic::run_robot(client, cfg);
  auto scenes = ic::make_robot_scenes(cfg.bench);
  RosNavPolicy policy(ros, log, cfg.width, cfg.height);  // episode 1: rgb8 + 32FC1
  const ic::RobotRun via_ros = ic::run_episodes(scenes, policy, cfg.bench);

  ASSERT_EQ(native.episodes.size(), 1u);
  ASSERT_EQ(via_ros.episodes.size(), 1u);
  const auto& a = via_ros.episodes[0];
  const auto& b = native.episodes[0];
  EXPECT_EQ(a.macro_steps, b.macro_steps);
  EXPECT_GT(a.macro_steps, 3);
  ASSERT_EQ(a.trace.positions.size(), b.trace.positions.size());
  for (std::size_t t = 0; t < a.trace.positions.size(); ++t) EXPECT_EQ(a.trace.positions[t], b.trace.positions[t]) << t;
  EXPECT_EQ(ic::format_nav_metrics(via_ros.mean), ic::format_nav_metrics(native.mean));
  std::printf("[ros2-ckpt] native %s\n[ros2-ckpt] ros2   %s\n", ic::format_nav_metrics(native.mean).c_str(),
              ic::format_nav_metrics(via_ros.mean).c_str());
  EXPECT_EQ(bridge.stop(), 0) << read_file(log);
  EXPECT_EQ(server.stop(), 0);
}
