// Shared by the clients tests: the server under test and running a CLI.
#pragma once

#include "insightmap/clients/client.hpp"
#include "insightmap/clients/process.hpp"
#include "insightmap/protocol/wire.hpp"

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include <array>
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>
#include <sys/wait.h>
#include <thread>
#include <vector>

namespace insightmap::clients::test_support {

// The test server's arguments: the domain on the localhost profile, no metrics, exits when idle.
inline std::vector<std::string> server_args(int domain, std::vector<std::string> extra = {}) {
  std::vector<std::string> args{"--domain", std::to_string(domain), "--qos", "localhost", "--metrics-port", "-1",
                                "--exit-after-idle", "120", "--log-level", "warn"};
  args.insert(args.end(), extra.begin(), extra.end());
  return args;
}

inline std::unique_ptr<ChildProcess> start_server(int domain, std::vector<std::string> extra = {}) {
  return std::make_unique<ChildProcess>(INSIGHTMAP_CLIENTS_SERVER, server_args(domain, std::move(extra)));
}

// Connects and waits for READY (throws after ~60 s or when the server died).
inline void wait_ready(Client& c, ChildProcess& server) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  for (;;) {
    if (!server.running()) throw std::runtime_error("the server exited before it was ready");
    try {
      c.connect();
      if (c.status().health() == wire::READY) return;
    } catch (const TimeoutError&) {
    }
    if (std::chrono::steady_clock::now() > deadline) throw std::runtime_error("server never READY");
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
}

struct CommandResult {
  int code = -1;
  std::string output;  // stdout and stderr
};
inline CommandResult run_command(const std::string& cmd) {
  CommandResult r;
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) throw std::runtime_error("popen failed: " + cmd);
  std::array<char, 4096> buf{};
  std::size_t n = 0;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) r.output.append(buf.data(), n);
  const int st = ::pclose(p);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

// A 64x48 camera and a frame of it at `step`: flat colour, depth 2.5 m, 0.1 m further along world +x
// per step (camera z along +x, y down).
inline wire::CameraIntrinsics intrinsics() {
  wire::CameraIntrinsics k;
  k.width(64), k.height(48), k.fx(51.2f), k.fy(51.2f), k.cx(32), k.cy(24);
  return k;
}

inline wire::RgbdFrame frame(std::uint32_t step) {
  cv::Mat rgb(48, 64, CV_8UC3, cv::Scalar(40 + step, 90, 160)), depth(48, 64, CV_32FC1, cv::Scalar(2.5f));
  wire::RgbdFrame f;
  f.step(step);
  f.rgb(protocol::encode_rgb(rgb, wire::ENC_JPEG));
  f.depth(protocol::encode_depth(depth, wire::ENC_RAW_DEPTH_F32));
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  T.translation() = Eigen::Vector3f(0.1f * static_cast<float>(step), 0, 1.25f);
  f.T_world_cam(protocol::pose_to_wire(T));
  return f;
}

}  // namespace insightmap::clients::test_support
