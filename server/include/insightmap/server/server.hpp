// insightmapd's core: endpoints (wire -> native at the edge), sessions, scenes, the scheduler and
// the DDS transport, wired together. The binary's main (tools/insightmapd.cpp) is run_insightmapd.
//
// Health: LOADING (engine being built and warmed up) -> READY -> DRAINING (SIGINT/SIGTERM or a
// bounded mode's limit: new model requests are REJECTED, queued/running ones finish or expire)
// -> exit 0. The transport answers from the start of LOADING: handshake and status say LOADING,
// everything that needs the scheduler (model work, cancel, reload) is REJECTED with retry-after
// until READY.
#pragma once

#include "insightmap/server/config.hpp"
#include "insightmap/server/engine.hpp"
#include "insightmap/server/metrics.hpp"
#include "insightmap/server/scheduler.hpp"
#include "insightmap/server/sessions.hpp"
#include "insightmap/server/transport.hpp"

#include <atomic>
#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace insightmap::server {

// Builds an engine for a checkpoint directory (loading weights, warming up). Throws with context.
using EngineFactory = std::function<std::unique_ptr<Engine>(const ServerConfig& config, const std::string& checkpoint)>;

class Server {
 public:
  Server(const ServerConfig& config, EngineFactory factory);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // LOADING: builds the engine, starts the scheduler and the transport; READY on return.
  // Throws when the engine or DDS entities cannot be created.
  void start();
  // The endpoint: validates, answers or enqueues. Any thread. `peer`: who sent it (its identity
  // owns the sessions it opens and the requests it may cancel; see docs/security.md).
  void handle(wire::Request&& request, const Peer& peer, bool overloaded);
  // DRAINING: rejects new model work, waits for queued and running work, stops the transport.
  void drain();
  // Periodic housekeeping from the main loop: idle session expiry, gauges.
  void tick();

  wire::HealthState health() const { return health_.load(); }
  std::uint64_t replies_sent() const { return replies_.load(); }
  std::uint64_t counted_replies() const { return counted_replies_.load(); }  // for --requests
  Clock::time_point last_request() const;
  const Metrics& metrics() const { return metrics_; }
  int metrics_port() const;

 private:
  void reply(wire::Reply& r, const wire::Request& req, const Peer& peer, Clock::time_point received);
  void reply_error(const wire::Request& req, const Peer& peer, Clock::time_point received, wire::ErrorCode code,
                   const std::string& field, const std::string& message, std::uint32_t retry_after_ms = 0);
  void on_open(const wire::Request& req, const Peer& peer, Clock::time_point t0);
  void on_observe(const wire::Request& req, const Peer& peer, Clock::time_point t0, bool then_act);
  void on_upload(const wire::Request& req, const Peer& peer, Clock::time_point t0);
  void on_status(const wire::Request& req, const Peer& peer, Clock::time_point t0);
  void submit(const wire::Request& req, const Peer& peer, Clock::time_point t0, Job job, double decode_ms,
              double memory_ms);
  // The session `id` when `peer` owns it (sessions opened on the open domain have no owner and
  // belong to everyone); nullptr otherwise, so another identity's session looks unknown.
  std::shared_ptr<NavSession> own_session(const std::string& id, const Peer& peer) const;
  wire::ModelInfo model_info() const;
  // The scheduler once start() has published it (null while LOADING). Endpoint threads read it
  // only through this acquire load: start() builds the scheduler in scheduler_owner_ and then
  // stores the pointer with release, so a non-null value points at a fully started scheduler.
  Scheduler* scheduler() const { return scheduler_.load(std::memory_order_acquire); }

  ServerConfig config_;
  std::optional<TransportSecurity> security_;  // from config.security_dir; nullopt = open domain
  EngineFactory factory_;
  Metrics metrics_;
  SessionStore sessions_;
  SceneStore scenes_;
  std::unique_ptr<Scheduler> scheduler_owner_;  // written by start() only, before the publication
  std::atomic<Scheduler*> scheduler_{nullptr};
  std::unique_ptr<DdsTransport> transport_;
  std::unique_ptr<MetricsHttpServer> http_;
  std::atomic<wire::HealthState> health_{wire::LOADING};
  std::atomic<std::uint64_t> replies_{0}, counted_replies_{0};
  std::atomic<std::int64_t> last_request_ns_{0};
};

// The whole binary: flags, config, signals (signalfd), bounded modes, exit codes.
// Returns the process exit code (0 after a clean drain, 1 on bad input with a one-line reason).
int run_insightmapd(int argc, char** argv, EngineFactory factory, const std::string& engine_description);

}  // namespace insightmap::server
