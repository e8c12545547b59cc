#include "insightmap/clients/ros2_bridge.hpp"

#include "insightmap/protocol/dds.hpp"
#include "insightmap/ros2/geometry_msgsPubSubTypes.h"
#include "insightmap/ros2/nav_msgsPubSubTypes.h"
#include "insightmap/ros2/sensor_msgsPubSubTypes.h"
#include "insightmap/ros2/std_msgsPubSubTypes.h"

#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <thread>

namespace insightmap::clients::ros2 {

namespace dds = eprosima::fastdds::dds;
using Clock = std::chrono::steady_clock;
using eprosima::fastrtps::types::ReturnCode_t;

namespace {

constexpr std::size_t kMaxImages = 8;   // per image topic: a few frames of slack for pairing
constexpr std::size_t kMaxPoses = 256;  // odometry usually runs faster than the camera

std::string seconds_text(std::int64_t ns) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.3f s", static_cast<double>(ns) * 1e-9);
  return buf;
}

// Calls `on_sample` for every valid sample a reader holds.
// Logs (from the listener's thread) a writer that cannot match: DDS itself reports it nowhere else.
template <typename Msg>
class TakeListener : public dds::DataReaderListener {
 public:
  explicit TakeListener(std::function<void(Msg&&)> on_sample) : on_sample_(std::move(on_sample)) {}
  void set_log(LogFn log) { log_ = std::move(log); }
  void on_data_available(dds::DataReader* reader) override {
    Msg msg;
    dds::SampleInfo info;
    while (reader->take_next_sample(&msg, &info) == ReturnCode_t::RETCODE_OK)
      if (info.valid_data) on_sample_(std::move(msg));
  }
  void on_requested_incompatible_qos(dds::DataReader* reader, const dds::RequestedIncompatibleQosStatus& status) override {
    if (!log_) return;
    const auto id = status.last_policy_id;
    log_(reader->get_topicdescription()->get_name() + ": a writer offers QoS incompatible with this reader (policy id " +
         std::to_string(id) + (id == dds::RELIABILITY_QOS_POLICY_ID
                                   ? ", RELIABILITY: it publishes best effort, this topic is read reliable"
                                   : id == dds::DURABILITY_QOS_POLICY_ID ? ", DURABILITY" : "") +
         "); its samples are not received");
  }

 private:
  std::function<void(Msg&&)> on_sample_;
  LogFn log_;
};

struct Stamped {
  std::int64_t stamp_ns = 0;
  Clock::time_point received;
};
struct ImageIn : Stamped {
  sensor_msgs::msg::Image msg;
};
struct PoseIn : Stamped {
  geometry_msgs::msg::Pose pose;
};

// Index of the entry of `q` nearest `stamp`, or -1 when `q` is empty.
template <typename T>
long nearest(const std::deque<T>& q, std::int64_t stamp) {
  long best = -1;
  std::int64_t best_d = 0;
  for (std::size_t i = 0; i < q.size(); ++i) {
    const std::int64_t d = std::llabs(q[i].stamp_ns - stamp);
    if (best < 0 || d < best_d) best = static_cast<long>(i), best_d = d;
  }
  return best;
}

}  // namespace

void BridgeConfig::validate() const {
  if (pose_source != "odometry" && pose_source != "pose")
    throw std::invalid_argument("pose-source: unknown '" + pose_source + "'; known: odometry, pose");
  if (encoding != "raw" && encoding != "png" && encoding != "jpeg")
    throw std::invalid_argument("encoding: unknown '" + encoding + "'; known: raw, png, jpeg");
  if (ros_qos != "ros2" && ros_qos != "localhost")
    throw std::invalid_argument("ros-qos: unknown '" + ros_qos + "'; known: ros2, localhost");
  if (ros_domain < 0 || ros_domain > 232)
    throw std::invalid_argument("ros-domain: " + std::to_string(ros_domain) + " not in 0-232");
  if (!(sync_tolerance_s > 0 && sync_tolerance_s <= 10))
    throw std::invalid_argument("sync-tolerance: " + std::to_string(sync_tolerance_s) + " s not in (0, 10]");
  if (!(pair_wait_s > 0 && pair_wait_s <= 60))
    throw std::invalid_argument("pair-wait: " + std::to_string(pair_wait_s) + " s not in (0, 60]");
  if (!(rate_hz >= 0 && rate_hz <= 1000)) throw std::invalid_argument("rate: " + std::to_string(rate_hz) + " Hz not in [0, 1000]");
  if (!(twist_speed > 0 && twist_speed < 10)) throw std::invalid_argument("twist-speed: must be in (0, 10) m/s");
  if (!(twist_turn_rate > 0 && twist_turn_rate < 10)) throw std::invalid_argument("twist-turn-rate: must be in (0, 10) rad/s");
  if (max_steps < 0) throw std::invalid_argument("max-steps: must be >= 0");
  if (!(exit_after_idle_s >= 0)) throw std::invalid_argument("exit-after-idle: must be >= 0 s");
  if (!mount.xyz.allFinite() || !mount.rpy.allFinite()) throw std::invalid_argument("camera mount: not finite");
  // Every topic name must map (throws naming it).
  for (const std::string* t : {&colour_topic, &depth_topic, &camera_info_topic, &odometry_topic, &pose_topic,
                               &instruction_topic, &action_topic, &twist_topic, &map_topic, &status_topic})
    (void)dds_topic(ns, *t);
}

struct Bridge::Impl {
  Client& client;
  BridgeConfig cfg;
  LogFn log;
  BridgeStats& stats;  // written by the run() thread only

  // ---- shared with the listener threads (under mutex) ----
  std::mutex mutex;
  std::condition_variable wake;
  std::deque<ImageIn> colours, depths;
  std::deque<PoseIn> poses;
  std::optional<sensor_msgs::msg::CameraInfo> camera_info;
  std::deque<std::string> instructions;
  Clock::time_point last_input = Clock::now();
  std::int64_t overflow_dropped = 0;  // colour images pushed out of a full queue (stats_ is run()'s)

  // ---- owned by the run() thread ----
  std::string session;
  wire::CameraIntrinsics session_camera;
  std::optional<std::string> waiting_instruction;  // no CameraInfo yet
  std::uint32_t step = 0;
  std::int64_t last_stepped_ns = std::numeric_limits<std::int64_t>::min();
  Clock::time_point last_step_time{};
  struct Logged {
    Clock::time_point at;
    int suppressed = 0;
  };
  std::map<std::string, Logged> last_logged;  // by kind of problem

  // ---- DDS (declared last: destroyed first, so no listener runs on a half-destroyed Impl) ----
  std::string t_colour, t_depth, t_info, t_pose, t_instruction, t_action, t_twist, t_map, t_status;
  TakeListener<sensor_msgs::msg::Image> colour_listener, depth_listener;
  TakeListener<sensor_msgs::msg::CameraInfo> info_listener;
  TakeListener<nav_msgs::msg::Odometry> odom_listener;
  TakeListener<geometry_msgs::msg::PoseStamped> pose_listener;
  TakeListener<std_msgs::msg::String> instruction_listener;
  std::unique_ptr<protocol::Participant> participant;
  dds::DataWriter* action_writer = nullptr;
  dds::DataWriter* twist_writer = nullptr;
  dds::DataWriter* map_writer = nullptr;
  dds::DataWriter* status_writer = nullptr;

  Impl(Client& c, BridgeConfig config, LogFn l, BridgeStats& s)
      : client(c),
        cfg(std::move(config)),
        log(std::move(l)),
        stats(s),
        colour_listener([this](sensor_msgs::msg::Image&& m) { push_image(colours, std::move(m)); }),
        depth_listener([this](sensor_msgs::msg::Image&& m) { push_image(depths, std::move(m)); }),
        info_listener([this](sensor_msgs::msg::CameraInfo&& m) {
          std::lock_guard<std::mutex> lock(mutex);
          camera_info = std::move(m);
          touch();
        }),
        odom_listener([this](nav_msgs::msg::Odometry&& m) { push_pose(m.header().stamp(), m.pose().pose()); }),
        pose_listener([this](geometry_msgs::msg::PoseStamped&& m) { push_pose(m.header().stamp(), m.pose()); }),
        instruction_listener([this](std_msgs::msg::String&& m) {
          std::lock_guard<std::mutex> lock(mutex);
          instructions.push_back(m.data());
          touch();
        }) {
    cfg.validate();
    colour_listener.set_log(log);
    depth_listener.set_log(log);
    info_listener.set_log(log);
    odom_listener.set_log(log);
    pose_listener.set_log(log);
    instruction_listener.set_log(log);
    t_colour = dds_topic(cfg.ns, cfg.colour_topic);
    t_depth = dds_topic(cfg.ns, cfg.depth_topic);
    t_info = dds_topic(cfg.ns, cfg.camera_info_topic);
    t_pose = dds_topic(cfg.ns, cfg.pose_source == "odometry" ? cfg.odometry_topic : cfg.pose_topic);
    t_instruction = dds_topic(cfg.ns, cfg.instruction_topic);
    t_action = dds_topic(cfg.ns, cfg.action_topic);
    t_twist = dds_topic(cfg.ns, cfg.twist_topic);
    t_map = dds_topic(cfg.ns, cfg.map_topic);
    t_status = dds_topic(cfg.ns, cfg.status_topic);

    // Endpoint profiles always come from ros2.xml; the participant from ros2.xml (a robot's
    // network) or localhost.xml (tests: loopback only).
    const std::string ros2_xml = protocol::qos_profile_path("ros2");
    protocol::load_profiles(ros2_xml);
    if (cfg.ros_qos == "localhost")
      participant = std::make_unique<protocol::Participant>(protocol::qos_profile_path("localhost"),
                                                            "insightmap_localhost", cfg.ros_domain);
    else
      participant = std::make_unique<protocol::Participant>(ros2_xml, "insightmap_ros2", cfg.ros_domain);
    auto& p = *participant;
    const dds::TypeSupport image_type(new sensor_msgs::msg::ImagePubSubType());
    const dds::TypeSupport string_type(new std_msgs::msg::StringPubSubType());
    p.reader(p.topic(t_colour, image_type), "ros2_sensor_data_reader", &colour_listener);
    p.reader(p.topic(t_depth, image_type), "ros2_sensor_data_reader", &depth_listener);
    p.reader(p.topic(t_info, dds::TypeSupport(new sensor_msgs::msg::CameraInfoPubSubType())), "ros2_default_reader",
             &info_listener);
    if (cfg.pose_source == "odometry")
      p.reader(p.topic(t_pose, dds::TypeSupport(new nav_msgs::msg::OdometryPubSubType())), "ros2_default_reader",
               &odom_listener);
    else
      p.reader(p.topic(t_pose, dds::TypeSupport(new geometry_msgs::msg::PoseStampedPubSubType())),
               "ros2_default_reader", &pose_listener);
    p.reader(p.topic(t_instruction, string_type), "ros2_default_reader", &instruction_listener);
    action_writer = p.writer(p.topic(t_action, string_type), "ros2_default_writer");
    status_writer = p.writer(p.topic(t_status, string_type), "ros2_default_writer");
    if (cfg.publish_twist)
      twist_writer = p.writer(p.topic(t_twist, dds::TypeSupport(new geometry_msgs::msg::TwistPubSubType())),
                              "ros2_default_writer");
    if (cfg.publish_map) map_writer = p.writer(p.topic(t_map, image_type), "ros2_sensor_data_writer");
  }

  ~Impl() {
    // Stop the listeners before the queues they write go away.
    participant.reset();
  }

  void touch() {
    last_input = Clock::now();
    wake.notify_one();
  }

  void push_image(std::deque<ImageIn>& q, sensor_msgs::msg::Image&& m) {
    std::lock_guard<std::mutex> lock(mutex);
    ImageIn in;
    in.stamp_ns = stamp_ns(m.header().stamp());
    in.received = Clock::now();
    in.msg = std::move(m);
    q.push_back(std::move(in));
    while (q.size() > kMaxImages) {
      if (&q == &colours) ++overflow_dropped;
      q.pop_front();
    }
    touch();
  }

  void push_pose(const builtin_interfaces::msg::Time& stamp, const geometry_msgs::msg::Pose& pose) {
    std::lock_guard<std::mutex> lock(mutex);
    PoseIn in;
    in.stamp_ns = stamp_ns(stamp);
    in.received = Clock::now();
    in.pose = pose;
    poses.push_back(std::move(in));
    while (poses.size() > kMaxPoses) poses.pop_front();
    touch();
  }

  // One line per kind of problem (a kind names the problem without its stamps, e.g.
  // "input: colour image: unknown encoding 'mono8'..."): the same kind again within 5 s is counted,
  // not logged, so a camera publishing a bad encoding at 30 Hz gives one line every 5 s.
  void report(const std::string& kind, const std::string& text) {
    const auto now = Clock::now();
    auto it = last_logged.find(kind);
    if (it != last_logged.end() && now - it->second.at < std::chrono::seconds(5)) {
      ++it->second.suppressed;
      return;
    }
    const int more = it == last_logged.end() ? 0 : it->second.suppressed;
    last_logged[kind] = Logged{now, 0};
    log(more > 0 ? text + " (and " + std::to_string(more) + " more like it before)" : text);
  }

  // A session event: logged, and published on the status topic so that a robot can wait for its
  // new session before it sends the episode's first frame (the instruction has no stamp).
  void announce(const std::string& text) {
    log(text);
    std_msgs::msg::String s;
    s.data(text);
    status_writer->write(&s);
  }

  void close_session() {
    if (session.empty()) return;
    try {
      client.close_session(session);
    } catch (const std::exception& e) {
      report("close: " + std::string(e.what()), "closing session " + session + " failed: " + e.what());
    }
    announce("session " + session + " closed after " + std::to_string(step) + " steps");
    session.clear();
  }

  // Opens a session for `text` with the current CameraInfo. False when there is none yet.
  bool open_session(const std::string& text, const std::optional<sensor_msgs::msg::CameraInfo>& info) {
    if (!info) {
      report("camera_info", "instruction waits for CameraInfo on " + t_info + " (none received yet)");
      return false;
    }
    wire::CameraIntrinsics k;
    try {
      k = intrinsics_from_camera_info(*info);
    } catch (const InputError& e) {
      report("camera_info: " + std::string(e.what()), std::string(e.what()) + " (on " + t_info + "); the instruction waits for a valid one");
      return false;
    }
    wire::SessionOptions options;
    options.return_map(cfg.publish_map);
    try {
      session = client.open_session(text, k, options).session_id();
    } catch (const std::exception& e) {
      ++stats.errors;
      report("open: " + std::string(e.what()), "opening a session for instruction '" + text + "' failed: " + e.what());
      return false;
    }
    session_camera = k;
    step = 0;
    ++stats.sessions;
    announce("session " + session + " opened for instruction '" + text + "' (camera " + std::to_string(k.width()) + "x" +
        std::to_string(k.height()) + ", fx " + std::to_string(k.fx()) + ")");
    return true;
  }

  // A colour image, the depth and the pose paired with it.
  struct Paired {
    ImageIn colour, depth;
    PoseIn pose;
  };

  // Takes the newest complete pairing newer than the last step; drops colours that are older than
  // it or waited longer than pair_wait (logging why). Caller holds `mutex`.
  std::optional<Paired> take_pairing() {
    const auto tol = static_cast<std::int64_t>(cfg.sync_tolerance_s * 1e9);
    const auto now = Clock::now();
    std::optional<Paired> best;
    long best_i = -1;
    for (long i = static_cast<long>(colours.size()) - 1; i >= 0; --i) {
      const ImageIn& c = colours[static_cast<std::size_t>(i)];
      if (c.stamp_ns <= last_stepped_ns) continue;
      const long d = nearest(depths, c.stamp_ns), p = nearest(poses, c.stamp_ns);
      if (d < 0 || p < 0) continue;
      if (std::llabs(depths[static_cast<std::size_t>(d)].stamp_ns - c.stamp_ns) > tol) continue;
      if (std::llabs(poses[static_cast<std::size_t>(p)].stamp_ns - c.stamp_ns) > tol) continue;
      best = Paired{c, depths[static_cast<std::size_t>(d)], poses[static_cast<std::size_t>(p)]};
      best_i = i;
      break;
    }
    // Give up what can no longer be stepped: everything older than the pairing taken, or already
    // stepped, or that waited too long.
    std::deque<ImageIn> keep;
    for (long i = 0; i < static_cast<long>(colours.size()); ++i) {
      ImageIn& c = colours[static_cast<std::size_t>(i)];
      if (i == best_i) continue;
      if (best_i >= 0 && i < best_i) {
        ++stats.skipped;
        continue;
      }
      if (c.stamp_ns <= last_stepped_ns) {
        ++stats.dropped;
        continue;
      }
      if (now - c.received > std::chrono::duration<double>(cfg.pair_wait_s)) {
        ++stats.dropped;
        explain_unpaired(c, tol);
        continue;
      }
      keep.push_back(std::move(c));
    }
    colours = std::move(keep);
    return best;
  }

  void explain_unpaired(const ImageIn& c, std::int64_t tol) {
    const std::string at = "colour image at " + seconds_text(c.stamp_ns);
    const long d = nearest(depths, c.stamp_ns), p = nearest(poses, c.stamp_ns);
    if (d < 0) {
      report("pairing: no depth", at + " dropped: no depth image received on " + t_depth);
    } else if (std::llabs(depths[static_cast<std::size_t>(d)].stamp_ns - c.stamp_ns) > tol) {
      report("pairing: depth too far", at + " dropped: nearest depth image is at " +
                            seconds_text(depths[static_cast<std::size_t>(d)].stamp_ns) + " (tolerance " +
                            seconds_text(tol) + ")");
    } else if (p < 0) {
      report("pose: none", at + " dropped: no pose received on " + t_pose);
    } else {
      report("pose: stale", at + " dropped: stale pose, the nearest on " + t_pose + " is at " +
                         seconds_text(poses[static_cast<std::size_t>(p)].stamp_ns) + " (tolerance " + seconds_text(tol) +
                         ")");
    }
  }

  void publish_reply(const wire::ActReply& act, std::int64_t stamp) {
    std_msgs::msg::String s;
    s.data(act.action_text());
    action_writer->write(&s);
    if (twist_writer) {
      geometry_msgs::msg::Twist t = twist_for_action(act.action(), cfg.twist_speed, cfg.twist_turn_rate);
      twist_writer->write(&t);
    }
    if (map_writer && act.map_image().encoding() != wire::ENC_NONE) {
      try {
        const cv::Mat rgb = protocol::decode_rgb(act.map_image(), "act.map_image");
        sensor_msgs::msg::Image m = image_from_rgb(rgb, stamp_from_ns(stamp), "insightmap_local_map");
        map_writer->write(&m);
      } catch (const std::exception& e) {
        report("map: " + std::string(e.what()), std::string("the reply's map could not be decoded: ") + e.what());
      }
    }
  }

  void do_step(Paired& pr) {
    cv::Mat rgb, depth;
    Eigen::Isometry3f T;
    try {
      rgb = colour_from_image(pr.colour.msg);
      depth = depth_from_image(pr.depth.msg);
      if (rgb.size() != depth.size())
        throw InputError("depth image " + std::to_string(depth.cols) + "x" + std::to_string(depth.rows) +
                         " differs from colour image " + std::to_string(rgb.cols) + "x" + std::to_string(rgb.rows) +
                         " (depth must be registered to the colour camera)");
      if (rgb.cols != static_cast<int>(session_camera.width()) || rgb.rows != static_cast<int>(session_camera.height()))
        throw InputError("colour image " + std::to_string(rgb.cols) + "x" + std::to_string(rgb.rows) +
                         " differs from the session's CameraInfo " + std::to_string(session_camera.width()) + "x" +
                         std::to_string(session_camera.height()));
      T = T_world_cam(pose_from_ros(pr.pose.pose), cfg.mount);
    } catch (const InputError& e) {
      ++stats.dropped;
      report("input: " + std::string(e.what()), std::string(e.what()) + " (frame at " + seconds_text(pr.colour.stamp_ns) + " dropped)");
      return;
    }
    wire::RgbdFrame f;
    f.step(step);
    const wire::ImageEncoding enc =
        cfg.encoding == "jpeg" ? wire::ENC_JPEG : cfg.encoding == "png" ? wire::ENC_PNG : wire::ENC_RAW_RGB8;
    f.rgb(protocol::encode_rgb(rgb, enc));
    f.depth(protocol::encode_depth(depth, wire::ENC_RAW_DEPTH_F32));
    f.T_world_cam(protocol::pose_to_wire(T));
    f.timestamp_ns(static_cast<std::uint64_t>(std::max<std::int64_t>(0, pr.colour.stamp_ns)));
    last_stepped_ns = pr.colour.stamp_ns;
    last_step_time = Clock::now();
    wire::Reply reply;
    try {
      const wire::ActReply act = client.observe_act(session, f, &reply);
      ++step;
      ++stats.steps;
      publish_reply(act, pr.colour.stamp_ns);
    } catch (const std::exception& e) {
      ++stats.errors;
      report("step: " + std::string(e.what()), "step " + std::to_string(step) + " of session " + session + " failed: " + e.what());
    }
  }

  void run(const std::atomic<bool>& stop) {
    while (!stop.load()) {
      std::deque<std::string> new_instructions;
      std::optional<sensor_msgs::msg::CameraInfo> info;
      std::optional<Paired> pairing;
      {
        std::unique_lock<std::mutex> lock(mutex);
        wake.wait_for(lock, std::chrono::milliseconds(50));
        if (cfg.exit_after_idle_s > 0 &&
            Clock::now() - last_input > std::chrono::duration<double>(cfg.exit_after_idle_s)) {
          log("no input for " + std::to_string(cfg.exit_after_idle_s) + " s: exiting (bounded mode)");
          break;
        }
        new_instructions.swap(instructions);
        info = camera_info;
      }
      for (auto& text : new_instructions) {
        close_session();
        waiting_instruction.reset();
        if (text.empty()) {
          log("empty instruction: no session until the next one");
          continue;
        }
        if (!open_session(text, info)) waiting_instruction = text;
      }
      if (waiting_instruction && info && open_session(*waiting_instruction, info)) waiting_instruction.reset();
      if (session.empty()) {
        std::lock_guard<std::mutex> lock(mutex);
        // Frames without a session wait (pair_wait) for an instruction, then are dropped.
        const auto now = Clock::now();
        while (!colours.empty() && now - colours.front().received > std::chrono::duration<double>(cfg.pair_wait_s)) {
          report("session: none", "colour image at " + seconds_text(colours.front().stamp_ns) +
                                " dropped: no instruction yet (publish a std_msgs/String on " + t_instruction + ")");
          colours.pop_front();
          ++stats.dropped;
        }
        continue;
      }
      if (cfg.rate_hz > 0 && last_step_time != Clock::time_point{} &&
          Clock::now() - last_step_time < std::chrono::duration<double>(1.0 / cfg.rate_hz))
        continue;
      {
        std::lock_guard<std::mutex> lock(mutex);
        pairing = take_pairing();
      }
      if (pairing) do_step(*pairing);
      if (cfg.max_steps > 0 && stats.steps >= cfg.max_steps) {
        log("reached --max-steps " + std::to_string(cfg.max_steps) + ": exiting (bounded mode)");
        break;
      }
    }
    close_session();
    // The writers publish asynchronously: without this, the last action of a bounded run could
    // still be in the writer's queue when the participant is deleted, and never arrive.
    for (dds::DataWriter* w : {action_writer, twist_writer, status_writer})
      if (w) w->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0));
    std::lock_guard<std::mutex> lock(mutex);
    stats.dropped += overflow_dropped;
    overflow_dropped = 0;
  }
};

Bridge::Bridge(Client& client, BridgeConfig config, LogFn log)
    : impl_(std::make_unique<Impl>(client, std::move(config), std::move(log), stats_)) {}

Bridge::~Bridge() = default;

void Bridge::run(const std::atomic<bool>& stop) { impl_->run(stop); }

std::string Bridge::topics_summary() const {
  const Impl& i = *impl_;
  std::string s = "in: " + i.t_colour + ", " + i.t_depth + ", " + i.t_info + ", " + i.t_pose + ", " + i.t_instruction +
                  "; out: " + i.t_action + ", " + i.t_status;
  if (i.twist_writer) s += ", " + i.t_twist;
  if (i.map_writer) s += ", " + i.t_map;
  return s;
}

}  // namespace insightmap::clients::ros2
