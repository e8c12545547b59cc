// The soak phase of insightmap-bench (issue 18 item 5; docs/benchmark.md): for `seconds`, robots
// that open a new session episode after episode, batch QA clients, and a churn of short-lived clients
// (a new client id each time), while the server's resident memory and session count are sampled
// once a second from its metrics endpoint.
//
// Pass: resident-memory slope under 0.5 MB/min over the last two thirds of the run, no INTERNAL
// reply, and the session gauge back to 0 after the robots closed their sessions.
#pragma once

#include "insightmap/clients/client.hpp"

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace insightmap::bench {

struct SoakConfig {
  double seconds = 180;
  int robots = 2;
  int qa_clients = 1;
  int episode_steps = 20;       // observe_act steps per session before it is closed
  int churn_threads = 3;        // threads creating short-lived clients (one status call each) back to back
  int metrics_port = 0;         // the server's; required
  clients::ClientOptions client;  // domain, QoS, timeout; name and id are set per client
  wire::CameraIntrinsics intrinsics;
  std::vector<wire::RgbdFrame> frames;
  std::string scene_id;         // an uploaded scene for the QA clients
};

// Runs the soak and returns its figures:
// {"seconds","episodes","steps","qa_answers","client_ids","errors","internal_replies",
//  "first_error","sessions_after","rss_mb":[[t_s, MB],...],"rss_start_mb","rss_end_mb",
//  "rss_slope_mb_per_min_last_two_thirds","pass"}.
// Throws std::invalid_argument when metrics_port is 0.
nlohmann::json run_soak(const SoakConfig& config);

// Least-squares slope of (t_s, MB) points with t >= from_s, in MB per minute (0 for < 2 points).
double slope_mb_per_min(const std::vector<std::pair<double, double>>& points, double from_s);

}  // namespace insightmap::bench
