#include "test_client.hpp"

#include "insightmap/protocol/reply_filter.hpp"

#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/topic/ContentFilteredTopic.hpp>
#include <opencv2/core.hpp>

#include <csignal>
#include <spawn.h>
#include <stdexcept>
#include <sys/wait.h>
#include <thread>

extern char** environ;

namespace insightmap::server::test_support {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;

TestClient::TestClient(int domain, const std::string& client_id) : id_(client_id) {
  protocol::register_wire_type_objects();
  const auto qos = protocol::qos_set("localhost");
  protocol::load_qos_set(qos);
  participant_ = std::make_unique<protocol::Participant>(qos.xml_path, qos.participant, domain);
  fdds::TypeSupport request_type(new wire::RequestPubSubType());
  fdds::TypeSupport reply_type(new wire::ReplyPubSubType());
  auto* request_topic = participant_->topic(protocol::kRequestTopic, request_type);
  auto* frames_topic = participant_->topic(protocol::kFramesTopic, request_type);
  auto* reply_topic = participant_->topic(protocol::kReplyTopic, reply_type);
  request_writer_ = participant_->writer(request_topic, qos.request_writer);
  frames_writer_ = participant_->writer(frames_topic, qos.frames_writer);
  filtered_ = protocol::create_reply_filter_topic(participant_->get(), reply_topic, id_);
  reply_reader_ = participant_->subscriber()->create_datareader_with_profile(filtered_, qos.reply_reader);
  if (!reply_reader_) throw std::runtime_error("cannot create the reply reader for " + id_);
}

TestClient::~TestClient() = default;  // the participant deletes its entities

bool TestClient::wait_for_server(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  if (!protocol::wait_for_readers(request_writer_, 1, timeout) || !protocol::wait_for_readers(frames_writer_, 1, timeout))
    return false;
  // The server's reply writer matches our reader a little after its readers matched our writers, and
  // a reply written before that is lost. Status probes (seqs far above the test's own) until one is
  // answered.
  for (std::uint64_t probe = std::uint64_t{1} << 62; std::chrono::steady_clock::now() < deadline; ++probe) {
    wire::Request st;
    st.kind(wire::REQ_STATUS);
    st.id().seq(probe);
    send(st);
    if (wait(probe, std::chrono::milliseconds(300))) return true;
  }
  return false;
}

std::uint64_t TestClient::send(wire::Request& request, bool frames) {
  request.protocol_version(request.protocol_version() ? request.protocol_version() : wire::WIRE_PROTOCOL_VERSION);
  request.id().client_id(request.id().client_id().empty() ? id_ : request.id().client_id());
  if (request.id().seq() == 0) request.id().seq(next_seq_++);
  auto* w = frames ? frames_writer_ : request_writer_;
  if (!w->write(&request)) throw std::runtime_error("write failed for seq " + std::to_string(request.id().seq()));
  return request.id().seq();
}

void TestClient::pump(std::chrono::milliseconds timeout) {
  if (!reply_reader_->wait_for_unread_message(
          eprosima::fastrtps::Duration_t(static_cast<int32_t>(timeout.count() / 1000),
                                         static_cast<uint32_t>((timeout.count() % 1000) * 1000000))))
    return;
  for (;;) {
    wire::Reply r;
    fdds::SampleInfo info;
    if (reply_reader_->take_next_sample(&r, &info) != ReturnCode_t::RETCODE_OK) break;
    if (!info.valid_data) continue;
    ++received_;
    if (r.client_id() != id_) {
      ++foreign_;
      continue;
    }
    pending_[r.seq()] = std::move(r);
  }
}

std::optional<wire::Reply> TestClient::wait(std::uint64_t seq, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    if (auto it = pending_.find(seq); it != pending_.end()) {
      auto r = std::move(it->second);
      pending_.erase(it);
      return r;
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return std::nullopt;
    pump(std::min(left, std::chrono::milliseconds(100)));
  }
}

wire::Reply TestClient::call(wire::Request request, std::chrono::milliseconds timeout, bool frames) {
  const auto seq = send(request, frames);
  auto r = wait(seq, timeout);
  if (!r) throw std::runtime_error(id_ + ": no reply to seq " + std::to_string(seq) + " (" +
                                   protocol::to_string(request.kind()) + ") within " +
                                   std::to_string(timeout.count()) + " ms");
  return *r;
}

ServerProcess::ServerProcess(const std::string& binary, std::vector<std::string> args, std::vector<std::string> env) {
  std::vector<std::string> all{binary};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::vector<std::string> envs;
  for (char** e = environ; *e; ++e) envs.emplace_back(*e);
  envs.insert(envs.end(), env.begin(), env.end());
  std::vector<char*> envp;
  for (auto& e : envs) envp.push_back(e.data());
  envp.push_back(nullptr);
  if (posix_spawn(&pid_, argv[0], nullptr, nullptr, argv.data(), envp.data()) != 0)
    throw std::runtime_error("cannot spawn " + binary);
}

ServerProcess::~ServerProcess() {
  if (code_ == -2 && pid_ > 0) stop(SIGKILL, std::chrono::seconds(5));
}

int ServerProcess::wait(std::chrono::milliseconds timeout) {
  if (code_ != -2) return code_;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    int status = 0;
    const pid_t r = waitpid(pid_, &status, WNOHANG);
    if (r == pid_) {
      code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
      return code_;
    }
    if (std::chrono::steady_clock::now() > deadline) return -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

int ServerProcess::stop(int signal, std::chrono::milliseconds timeout) {
  if (code_ != -2) return code_;
  ::kill(pid_, signal);
  const int c = wait(timeout);
  if (c == -1 && code_ == -2) {
    ::kill(pid_, SIGKILL);
    wait(std::chrono::seconds(5));
    code_ = -1;
  }
  return code_;
}

std::string server_binary() { return INSIGHTMAP_SERVER_UNDER_TEST; }

wire::Request make_request(wire::RequestKind kind) {
  wire::Request r;
  r.protocol_version(wire::WIRE_PROTOCOL_VERSION);
  r.kind(kind);
  r.priority(wire::PRIO_BATCH);
  return r;
}

bool ServerProcess::running() { return wait(std::chrono::milliseconds(0)) == -1 && code_ == -2; }

void wait_ready(TestClient& client, std::chrono::milliseconds timeout, ServerProcess* process) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!client.wait_for_server(std::chrono::milliseconds(200))) {
    if (process && !process->running()) throw std::runtime_error("the server exited before it was ready");
    if (std::chrono::steady_clock::now() > deadline)
      throw std::runtime_error("server's readers never matched " + client.id());
  }
  while (std::chrono::steady_clock::now() < deadline) {
    auto r = client.call(make_request(wire::REQ_STATUS), std::chrono::seconds(10));
    if (r.status().health() == wire::READY) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  throw std::runtime_error("server never reported READY");
}

wire::CameraIntrinsics test_intrinsics(int width, int height) {
  wire::CameraIntrinsics k;
  k.width(static_cast<uint32_t>(width));
  k.height(static_cast<uint32_t>(height));
  k.fx(static_cast<float>(width) * 0.8f);
  k.fy(static_cast<float>(width) * 0.8f);
  k.cx(static_cast<float>(width) / 2.0f);
  k.cy(static_cast<float>(height) / 2.0f);
  return k;
}

namespace {
// Camera looking along world direction yaw (x right, y down, z forward in the camera), z up world.
Eigen::Isometry3f camera_pose(const Eigen::Vector3f& position, float yaw) {
  const Eigen::Vector3f fwd(std::cos(yaw), std::sin(yaw), 0.0f);
  const Eigen::Vector3f down(0, 0, -1);
  const Eigen::Vector3f right = down.cross(fwd);
  Eigen::Matrix3f R;
  R.col(0) = right;
  R.col(1) = down;
  R.col(2) = fwd;
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() = R;
  T.translation() = position;
  return T;
}
void fill_images(int width, int height, float wall_m, std::uint32_t seed, cv::Mat& rgb, cv::Mat& depth) {
  rgb.create(height, width, CV_8UC3);
  depth.create(height, width, CV_32FC1);
  for (int v = 0; v < height; ++v)
    for (int u = 0; u < width; ++u) {
      rgb.at<cv::Vec3b>(v, u) = cv::Vec3b(static_cast<uint8_t>((u * 7 + seed * 13) & 255),
                                          static_cast<uint8_t>((v * 11) & 255), static_cast<uint8_t>((u + v) & 255));
      depth.at<float>(v, u) = wall_m + 0.002f * static_cast<float>(u);
    }
}
}  // namespace

wire::RgbdFrame test_frame(std::uint32_t step, const Eigen::Vector3f& position, float wall_m, int width, int height) {
  cv::Mat rgb, depth;
  fill_images(width, height, wall_m, step, rgb, depth);
  wire::RgbdFrame f;
  f.step(step);
  f.rgb(protocol::encode_rgb(rgb, wire::ENC_JPEG));
  f.depth(protocol::encode_depth(depth, wire::ENC_RAW_DEPTH_F32));
  f.T_world_cam(protocol::pose_to_wire(camera_pose(position, 0.0f)));
  f.timestamp_ns(1000000000ull * step);
  return f;
}

wire::SceneView test_scene_view(const Eigen::Vector3f& position, float yaw, int width, int height) {
  cv::Mat rgb, depth;
  fill_images(width, height, 2.5f, static_cast<std::uint32_t>(yaw * 100), rgb, depth);
  wire::SceneView v;
  v.rgb(protocol::encode_rgb(rgb, wire::ENC_PNG));
  v.depth(protocol::encode_depth(depth, wire::ENC_PNG));
  v.T_world_cam(protocol::pose_to_wire(camera_pose(position, yaw)));
  v.intrinsics(test_intrinsics(width, height));
  return v;
}

double status_counter(const wire::Reply& status, const std::string& name) {
  for (const auto& c : status.status().counters())
    if (c.name() == name) return c.value();
  return 0.0;
}

}  // namespace insightmap::server::test_support
