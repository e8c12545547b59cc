// Minimal test client of insightmapd (the real client library lives in clients/): one DDS
// participant, writers on insightmap/request and insightmap/frames, a reader on insightmap/reply
// through the content-filtered topic "client_id = '<mine>'". Replies are matched to requests by
// seq; anything that arrives with another client id is counted in foreign_replies() (must stay 0).
// Also: spawning the server binary and synthetic RGB-D frames.
#pragma once

#include "insightmap/protocol/dds.hpp"
#include "insightmap/protocol/wire.hpp"
#include "insightmap/wire/insightmapPubSubTypes.h"

#include <Eigen/Geometry>
#include <sys/types.h>

#include <chrono>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace insightmap::server::test_support {

class TestClient {
 public:
  TestClient(int domain, const std::string& client_id);
  ~TestClient();
  TestClient(const TestClient&) = delete;
  TestClient& operator=(const TestClient&) = delete;

  const std::string& id() const { return id_; }
  // Waits until the server's readers on insightmap/request and frames matched us and a status
  // request came back (so the server's reply writer matched our reader too).
  bool wait_for_server(std::chrono::milliseconds timeout);
  // Fills protocol_version and id (next seq unless `seq` is given) and writes the request to
  // the request topic (frames=false) or the frames topic. Returns the seq.
  std::uint64_t send(wire::Request& request, bool frames = false);
  // The reply to `seq`; nullopt after timeout. Replies to other seqs are kept for later waits.
  std::optional<wire::Reply> wait(std::uint64_t seq, std::chrono::milliseconds timeout);
  // send + wait; throws std::runtime_error on timeout.
  wire::Reply call(wire::Request request, std::chrono::milliseconds timeout = std::chrono::seconds(30),
                   bool frames = false);
  std::size_t foreign_replies() const { return foreign_; }
  std::size_t replies_received() const { return received_; }

 private:
  void pump(std::chrono::milliseconds timeout);
  std::string id_;
  std::uint64_t next_seq_ = 1;
  std::unique_ptr<protocol::Participant> participant_;
  eprosima::fastdds::dds::DataWriter* request_writer_ = nullptr;
  eprosima::fastdds::dds::DataWriter* frames_writer_ = nullptr;
  eprosima::fastdds::dds::DataReader* reply_reader_ = nullptr;
  eprosima::fastdds::dds::ContentFilteredTopic* filtered_ = nullptr;
  std::map<std::uint64_t, wire::Reply> pending_;
  std::size_t foreign_ = 0, received_ = 0;
};

// A running server process (SIGTERM + wait in stop() / the destructor).
class ServerProcess {
 public:
  // binary: full path; args after it. env: extra "K=V" entries.
  ServerProcess(const std::string& binary, std::vector<std::string> args, std::vector<std::string> env = {});
  ~ServerProcess();
  pid_t pid() const { return pid_; }
  // Sends SIGTERM (or `signal`) and waits up to `timeout`; returns the exit code (-1 killed/timeout).
  int stop(int signal = 15, std::chrono::milliseconds timeout = std::chrono::seconds(30));
  // Waits for the process to exit on its own; returns exit code or -1 on timeout.
  int wait(std::chrono::milliseconds timeout);
  bool running();

 private:
  pid_t pid_ = -1;
  int code_ = -2;
};

// The binary tests run: insightmapd-testengine (tests/server) or the real insightmapd.
std::string server_binary();

// Handshake until the server reports READY in a status reply (or throw after timeout).
// Fails fast (throws) when `process` is given and has exited.
class ServerProcess;
void wait_ready(TestClient& client, std::chrono::milliseconds timeout = std::chrono::seconds(60),
                ServerProcess* process = nullptr);

wire::Request make_request(wire::RequestKind kind);

// A synthetic camera and frame: a room whose back wall is `wall_m` metres in front of the camera,
// a textured RGB image, raw float depth; camera at `position`, looking along world +x, z up.
wire::CameraIntrinsics test_intrinsics(int width = 64, int height = 48);
wire::RgbdFrame test_frame(std::uint32_t step, const Eigen::Vector3f& position, float wall_m = 3.0f,
                           int width = 64, int height = 48);
// A scene view of the same kind (for upload), looking along yaw (radians about +z).
wire::SceneView test_scene_view(const Eigen::Vector3f& position, float yaw, int width = 64, int height = 48);

// Value of one series in a status reply's counters ("insightmap_requests_total{...}"); 0 if absent.
double status_counter(const wire::Reply& status, const std::string& name);

}  // namespace insightmap::server::test_support
