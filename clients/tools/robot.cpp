// insightmap-robot: a simulated robot running episodes of the embedded benchmark closed loop
// through insightmapd (docs/clients.md).
#include "insightmap/clients/robot.hpp"
#include "insightmap/clients/stats.hpp"
#include "insightmap/eval/score_io.hpp"

#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <iostream>

int main(int argc, char** argv) {
  namespace ic = insightmap::clients;
  CLI::App app{"insightmap-robot: simulated robot driven by insightmapd over DDS; prints navigation metrics"};
  ic::RobotConfig cfg;
  cfg.bench.episodes = 2;
  cfg.bench.scenes = 1;
  cfg.bench.tasks = {insightmap::tasks::TaskKind::navigation};
  ic::ClientOptions co;
  co.name = "robot";
  std::string encoding = "jpeg", scene_seeds, trajectory_png, metrics_json, checkpoint;
  int timeout_ms = 30000, discovery_ms = 30000;
  app.add_option("--domain", co.domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--qos", co.qos, "QoS set: localhost | robot_wifi");
  app.add_option("--security-dir", co.security_dir,
                 "DDS Security: this client's identity folder of scripts/dds-security-keys (docs/security.md)");
  app.add_option("--encoding", encoding, "frame encoding: raw | png | jpeg");
  app.add_option("--width", cfg.width, "frame width (px)");
  app.add_option("--height", cfg.height, "frame height (px)");
  app.add_option("--rate", cfg.rate_hz, "max macro steps per second (0 = as fast as replies come)");
  app.add_option("--odometry-noise", cfg.odometry_noise_m, "std-dev (m) of the per-step odometry random walk");
  app.add_option("--noise-seed", cfg.noise_seed, "seed of the odometry noise");
  app.add_option("--episodes", cfg.bench.episodes, "navigation episodes in all (bounded mode)")->check(CLI::PositiveNumber);
  app.add_option("--scenes", cfg.bench.scenes, "scenes of the split the episodes are spread over")->check(CLI::PositiveNumber);
  app.add_option("--split", cfg.bench.split, "train | val_seen | val_unseen");
  app.add_option("--scene-seeds", scene_seeds, "A-B: explicit scene seeds instead of a split");
  app.add_option("--seed", cfg.bench.seed, "benchmark seed (as insightmap-eval --seed)");
  app.add_option("--max-low-steps", cfg.bench.max_low_steps, "low-level step limit per episode")->check(CLI::PositiveNumber);
  app.add_option("--timeout-ms", timeout_ms, "per-attempt reply timeout")->check(CLI::PositiveNumber);
  app.add_option("--retries", co.retries, "resends of a timed-out request (same id)")->check(CLI::NonNegativeNumber);
  app.add_option("--discovery-ms", discovery_ms, "how long to wait for a server")->check(CLI::PositiveNumber);
  app.add_option("--checkpoint", checkpoint,
                 "checkpoint the server serves: its corpus.json settings draw the episodes, "
                 "as insightmap-eval does");
  app.add_option("--trajectory-png", trajectory_png, "write the first episode's path over a top-down scene view");
  app.add_option("--metrics-json", metrics_json, "write per-episode metrics (insightmap-score nav format)");
  CLI11_PARSE(app, argc, argv);
  try {
    cfg.encoding = ic::parse_frame_encoding(encoding);
    if (!scene_seeds.empty()) cfg.bench.scene_seeds = insightmap::eval::parse_scene_seeds(scene_seeds);
    co.timeout = std::chrono::milliseconds(timeout_ms);
    co.discovery_timeout = std::chrono::milliseconds(discovery_ms);
    if (!checkpoint.empty()) {
      if (!std::filesystem::is_directory(checkpoint))
        throw std::invalid_argument("checkpoint: '" + checkpoint + "' is not a directory");
      const auto keys = ic::apply_checkpoint_nav_settings(checkpoint, cfg.bench);
      std::printf("episode settings from %s: %zu keys\n", checkpoint.c_str(), keys.size());
    }
    cfg.validate();
    ic::Client client(co);
    const auto& info = client.connect();
    client.wait_ready(std::chrono::milliseconds(discovery_ms) + std::chrono::seconds(120));  // model loading
    std::printf("server %s (protocol %u), model %s%s\n", info.server_version.c_str(), info.protocol_version,
                info.model.name().c_str(), info.model.trained() ? "" : " (untrained)");
    auto scenes = ic::make_robot_scenes(cfg.bench);
    ic::RemoteNavPolicy policy(client, cfg);
    const ic::RobotRun run =
        ic::run_episodes(scenes, policy, cfg.bench, [](const std::string& line) { std::printf("%s\n", line.c_str()); });
    std::vector<double> rtt;
    for (const auto& s : run.steps) rtt.push_back(s.round_trip_ms);
    const auto sum = ic::summarize(rtt);
    std::printf("split %s, %zu episodes, %zu steps, %.1f s; step round trip p50 %.2f ms p99 %.2f ms\n",
                cfg.bench.split_label().c_str(), run.episodes.size(), run.steps.size(), run.seconds, sum.p50, sum.p99);
    std::printf("metrics: %s\n", ic::format_nav_metrics(run.mean).c_str());
    if (!trajectory_png.empty()) {
      ic::write_trajectory_png(scenes.front(), run.episodes.front(), trajectory_png);
      std::printf("trajectory figure: %s\n", trajectory_png.c_str());
    }
    if (!metrics_json.empty()) {
      std::vector<insightmap::eval::NavEpisode> traces;
      std::vector<insightmap::eval::NavMetrics> per;
      for (const auto& e : run.episodes) traces.push_back(e.trace), per.push_back(e.metrics);
      ic::write_file_atomic(metrics_json, insightmap::eval::nav_report_json(traces, per).dump(2) + "\n");
    }
  } catch (const std::exception& e) {
    std::cerr << "insightmap-robot: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
