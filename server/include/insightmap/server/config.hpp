// insightmapd configuration: a JSON file (configs/server/default.json) whose keys mirror these
// structs, overridden by command-line flags. Every field has a default; validate() names the bad one.
#pragma once

#include "insightmap/server/scheduler.hpp"
#include "insightmap/server/sessions.hpp"

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace insightmap::server {

struct ServerConfig {
  std::string checkpoint = "models/insightmap-tiny";  // checkpoint directory
  std::string random_init;       // model config JSON: write a random BAGEL-format checkpoint there first (start-up only)
  // REQ_RELOAD loads only checkpoints inside this directory ("" = the start-up checkpoint's
  // parent), and never writes one (random_init does not apply to reloads).
  std::string reload_dir;
  int domain = 0;                // DDS domain id
  std::string qos = "localhost"; // protocol::qos_set name
  // DDS Security: the server's identity folder of scripts/dds-security-keys ("" = off: the domain
  // is open, and insightmapd logs a domain_open warning at start). docs/security.md.
  std::string security_dir;
  int metrics_port = 9464;       // 127.0.0.1 only; 0 = pick a free port; -1 = off
  int endpoint_threads = 2;      // validation / image decoding / TSDF workers
  int default_deadline_ms = 30000;
  int max_deadline_ms = 120000;  // a request's deadline_ms above this is INVALID_ARGUMENT
  int drain_timeout_ms = 10000;  // SIGTERM: queued and running work gets this long, then REJECTED
  int max_image_px = 1024;       // per side
  std::uint64_t max_requests = 0;      // bounded mode: drain and exit after this many replies (0 = no limit)
  double exit_after_idle_s = 0;        // bounded mode: drain and exit after this long without a request
  std::string log_level = "info";
  std::string decode_weights = "f32";  // f32 | bf16: the weights decoding reads (BagelEngineOptions)
  SchedulerConfig scheduler;
  SessionConfig session;
  SceneConfig scene;

  void validate() const;
  nlohmann::json to_json() const;
  // Unknown keys are errors (a typo must not silently fall back to a default).
  static ServerConfig from_json(const nlohmann::json& j);
  static ServerConfig load(const std::string& path);  // throws std::runtime_error naming the file
};

// A checkpoint trained by insightmap-train records the settings its corpus was built with
// (corpus.json). The input-shaping ones replace session.* (history views, view/map pixels, map
// extent, voxel size, history gamma, map variant) and scene.* (view/map pixels, voxel size), so a
// robot's inputs are drawn exactly as the training examples were. Returns "session.view_px=28"-style
// entries for what changed; nothing without corpus.json. Throws std::runtime_error naming the file
// when it is unreadable or a value is invalid.
std::vector<std::string> apply_checkpoint_corpus(ServerConfig& config);

}  // namespace insightmap::server
