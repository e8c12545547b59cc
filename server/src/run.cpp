// run_insightmapd: flags -> config -> Server -> main loop on a signalfd -> drain -> exit code.
#include "insightmap/server/log.hpp"
#include "insightmap/server/server.hpp"

#include <CLI/CLI.hpp>

#include <poll.h>
#include <signal.h>
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <iostream>

namespace insightmap::server {

namespace {
std::atomic<int> g_signal{0};
int g_signal_pipe[2] = {-1, -1};
extern "C" void on_signal(int sig) {
  g_signal.store(sig);
  const char c = 1;
  [[maybe_unused]] const ssize_t n = ::write(g_signal_pipe[1], &c, 1);
}
// The second wall against decompression bombs (the first: protocol::decode_rgb/decode_depth check
// the PNG/JPEG header before decoding). OpenCV reads OPENCV_IO_MAX_IMAGE_PIXELS once, into a
// namespace-scope static of libopencv_imgcodecs initialised when the library loads, i.e. before
// main: a setenv() here would be too late. So when the variable is unset or above `pixels`
// (max_image_px squared), the process sets it and re-executes itself (same pid, same argv) before
// it has started any DDS entity or thread of its own. A smaller value already in the environment is
// kept. Returns 0 to go on (the wall is in force), 1 after a one-line reason when execv failed.
int reexec_with_pixel_wall(char** argv, std::uint64_t pixels) {
  if (const char* v = std::getenv("OPENCV_IO_MAX_IMAGE_PIXELS")) {
    char* end = nullptr;
    const unsigned long long have = std::strtoull(v, &end, 10);
    if (end != v && *end == '\0' && have > 0 && have <= pixels) return 0;
  }
  const std::string value = std::to_string(pixels);
  ::setenv("OPENCV_IO_MAX_IMAGE_PIXELS", value.c_str(), 1);
  ::execv("/proc/self/exe", argv);
  std::cerr << "insightmapd: cannot re-execute itself to set OPENCV_IO_MAX_IMAGE_PIXELS=" << value << " ("
            << std::strerror(errno) << "); start it with that variable set\n";
  return 1;
}

}  // namespace

int run_insightmapd(int argc, char** argv, EngineFactory factory, const std::string& engine_description) {
  CLI::App app{"insightmapd: serves the InsightMap model over DDS (navigation, QA, grounding, imagine).\n"
               "Engine: " + engine_description};
  std::string config_path, checkpoint, random_init, qos, log_level, decode_weights, security_dir;
  int domain = -1, metrics_port = -2, max_queue = -1, max_active = -1, token_budget = -1, deadline_ms = -1;
  std::uint64_t requests = 0;
  double exit_after_idle = -1;
  bool no_prefix_cache = false, print_config = false;
  app.add_option("--config", config_path, "server config JSON (configs/server/default.json)");
  app.add_option("--checkpoint", checkpoint, "checkpoint directory (default models/insightmap-tiny)");
  app.add_option("--random-init", random_init,
                 "model config JSON: write a randomly initialised BAGEL-format checkpoint to --checkpoint first "
                 "(when it does not exist) and serve it");
  app.add_option("--domain", domain, "DDS domain id [0, 232]");
  app.add_option("--qos", qos, "QoS profile set: localhost | robot_wifi");
  app.add_option("--security-dir", security_dir,
                 "DDS Security: the server's identity folder of scripts/dds-security-keys (authenticated, "
                 "access-controlled, encrypted; docs/security.md). Without it the domain is open");
  app.add_option("--metrics-port", metrics_port, "Prometheus port on 127.0.0.1 (0 = any free port, -1 = off)");
  app.add_option("--max-queue", max_queue, "queued requests per priority class before REJECTED");
  app.add_option("--max-active", max_active, "sequences in prefill/decode at once");
  app.add_option("--token-budget", token_budget, "tokens per scheduler step");
  app.add_option("--deadline-ms", deadline_ms, "default per-request deadline (raises max_deadline_ms to it if needed)");
  app.add_flag("--no-prefix-cache", no_prefix_cache, "prefill every scene prefix per request (for comparisons)");
  app.add_option("--requests", requests, "bounded mode: drain and exit 0 after this many replies (0 = unbounded)");
  app.add_option("--exit-after-idle", exit_after_idle, "bounded mode: drain and exit 0 after S seconds without requests");
  app.add_option("--log-level", log_level, "debug | info | warn | error");
  app.add_option("--decode-weights", decode_weights,
                 "f32 | bf16: weights decoding reads (bf16: half the bytes, ~2x faster per token, outputs within "
                 "bfloat16 precision of f32's)");
  app.add_flag("--print-config", print_config, "print the effective config as JSON and exit");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  ServerConfig config;
  try {
    if (!config_path.empty()) config = ServerConfig::load(config_path);
    if (!checkpoint.empty()) config.checkpoint = checkpoint;
    if (!random_init.empty()) config.random_init = random_init;
    if (domain >= 0) config.domain = domain;
    if (!qos.empty()) config.qos = qos;
    if (!security_dir.empty()) config.security_dir = security_dir;
    if (metrics_port != -2) config.metrics_port = metrics_port;
    if (max_queue >= 0) config.scheduler.max_queue = static_cast<std::size_t>(max_queue);
    if (max_active >= 0) config.scheduler.max_active = static_cast<std::size_t>(max_active);
    if (token_budget >= 0) config.scheduler.token_budget = static_cast<std::size_t>(token_budget);
    if (deadline_ms >= 0) {
      config.default_deadline_ms = deadline_ms;
      // The flag asks for this default: the limit a client may ask for is at least as long.
      config.max_deadline_ms = std::max(config.max_deadline_ms, deadline_ms);
    }
    if (no_prefix_cache) config.scheduler.prefix_cache = false;
    if (requests) config.max_requests = requests;
    if (exit_after_idle >= 0) config.exit_after_idle_s = exit_after_idle;
    if (!log_level.empty()) config.log_level = log_level;
    if (!decode_weights.empty()) config.decode_weights = decode_weights;
    config.validate();
  } catch (const std::exception& e) {
    std::cerr << "insightmapd: " << e.what() << "\n";
    return 1;
  }
  if (!print_config) {
    const std::uint64_t pixels = static_cast<std::uint64_t>(config.max_image_px) * static_cast<std::uint64_t>(config.max_image_px);
    if (reexec_with_pixel_wall(argv, pixels) != 0) return 1;
  }
  try {
    set_log_level(config.log_level);
    const auto changed = apply_checkpoint_corpus(config);
    if (!changed.empty()) {
      nlohmann::json list = changed;
      log_event("info", "checkpoint_corpus_settings", {{"checkpoint", config.checkpoint}, {"applied", list}});
    }
  } catch (const std::exception& e) {
    std::cerr << "insightmapd: " << e.what() << "\n";
    return 1;
  }
  if (print_config) {
    std::cout << config.to_json().dump(2) << "\n";
    return 0;
  }

  // SIGINT/SIGTERM only set an atomic flag and write one byte to a self-pipe (both
  // async-signal-safe); the main loop below polls the pipe and drains. No work runs in the handler.
  // (A signalfd alone is not enough: a thread that a shared library starts before main() does not
  // block the signals, and a process-directed signal may be delivered to it.)
  if (::pipe2(g_signal_pipe, O_CLOEXEC | O_NONBLOCK) != 0) {
    std::cerr << "insightmapd: pipe failed\n";
    return 1;
  }
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  ::sigaction(SIGINT, &sa, nullptr);
  ::sigaction(SIGTERM, &sa, nullptr);
  const int sfd = g_signal_pipe[0];

  std::unique_ptr<Server> server;
  try {
    server = std::make_unique<Server>(config, std::move(factory));
    server->start();
  } catch (const std::exception& e) {
    log_event("error", "start_failed", {{"error", e.what()}});
    std::cerr << "insightmapd: " << e.what() << "\n";
    return 1;
  }
  const auto started = Clock::now();
  std::string reason;
  for (;;) {
    pollfd p{sfd, POLLIN, 0};
    ::poll(&p, 1, 100);
    if (const int sig = g_signal.load()) {
      reason = sig == SIGINT ? "SIGINT" : "SIGTERM";
      break;
    }
    server->tick();
    if (config.max_requests && server->counted_replies() >= config.max_requests) {
      reason = "request limit";
      break;
    }
    if (config.exit_after_idle_s > 0) {
      auto last = server->last_request();
      if (last.time_since_epoch().count() == 0) last = started;
      if (Clock::now() - last > std::chrono::duration<double>(config.exit_after_idle_s)) {
        reason = "idle";
        break;
      }
    }
  }
  log_event("info", "shutdown", {{"reason", reason}});
  server->drain();
  const auto replies = server->replies_sent();
  server.reset();
  ::close(g_signal_pipe[0]);
  ::close(g_signal_pipe[1]);
  log_event("info", "exit", {{"code", 0}, {"replies", replies}});
  return 0;
}

}  // namespace insightmap::server
