#include "insightmap/server/server.hpp"

#include "insightmap/model/tokenizer.hpp"
#include "insightmap/protocol/wire.hpp"
#include "insightmap/server/log.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

namespace insightmap::server {

namespace {

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

// Rejects text the task layout would refuse anyway, at the edge, naming the field.
void check_text(const std::string& text, const std::string& field, bool required, std::size_t max_len = 2000) {
  if (required && text.empty()) throw protocol::FieldError(field, "must not be empty");
  if (text.size() > max_len)
    throw protocol::FieldError(field, "is " + std::to_string(text.size()) + " bytes; the limit is " + std::to_string(max_len));
  if (const auto bad = model::invalid_utf8_offset(text))
    throw protocol::FieldError(field, "is not valid UTF-8 (byte offset " + std::to_string(*bad) + ")");
  if (text.find("<|") != std::string::npos)
    throw protocol::FieldError(field, "contains a special-token spelling \"<|\"");
}

// REQ_RELOAD's directory must lie inside the configured reload directory (symbolic links and ".."
// resolved first), so a client cannot make the server read an arbitrary path.
void check_reload_dir(const ServerConfig& config, const std::string& dir) {
  namespace fs = std::filesystem;
  const fs::path root_cfg = config.reload_dir.empty() ? fs::path(config.checkpoint).parent_path() : fs::path(config.reload_dir);
  std::error_code root_ec, want_ec;
  const fs::path root = fs::weakly_canonical(fs::absolute(root_cfg.empty() ? fs::path(".") : root_cfg), root_ec);
  const fs::path want = fs::weakly_canonical(fs::absolute(dir), want_ec);
  const auto [r, w] = std::mismatch(root.begin(), root.end(), want.begin(), want.end());
  if (root_ec || want_ec || r != root.end())
    throw protocol::FieldError("reload.checkpoint_dir", "'" + dir + "' is outside the reload directory '" +
                                                            root.string() + "' (server config reload_dir)");
}

// The request's body member for its kind (the IDL's Request field names).
std::string section_of(wire::RequestKind kind) {
  switch (kind) {
    case wire::REQ_HANDSHAKE: return "handshake";
    case wire::REQ_STATUS: return "status";
    case wire::REQ_OPEN_SESSION: return "open_session";
    case wire::REQ_OBSERVE:
    case wire::REQ_OBSERVE_ACT: return "observe";
    case wire::REQ_ACT: return "act";
    case wire::REQ_CLOSE_SESSION: return "close_session";
    case wire::REQ_UPLOAD_SCENE: return "upload_scene";
    case wire::REQ_QA: return "qa";
    case wire::REQ_GROUND: return "ground";
    case wire::REQ_IMAGINE: return "imagine";
    case wire::REQ_CANCEL: return "cancel";
    case wire::REQ_RELOAD: return "reload";
  }
  return "kind";
}

// The field an std::invalid_argument from a library names: its text before the first colon when
// that is a path inside this request's body ("observe.frame.step: ..."); otherwise (a library's
// own name, "tsdf: ...") the body itself, so a client is never told a field that does not exist.
std::string field_of(const std::string& message, wire::RequestKind kind) {
  const std::string section = section_of(kind);
  const std::string head = message.substr(0, message.find(':'));
  if (head == section || head.rfind(section + ".", 0) == 0) return head;
  return section;
}

PinholeCamera camera_from_wire(const wire::CameraIntrinsics& k, const std::string& field, int max_px) {
  PinholeCamera c;
  c.width = static_cast<int>(k.width());
  c.height = static_cast<int>(k.height());
  c.fx = k.fx();
  c.fy = k.fy();
  c.cx = k.cx();
  c.cy = k.cy();
  if (k.width() == 0 || k.width() > static_cast<uint32_t>(max_px))
    throw protocol::FieldError(field + ".width", std::to_string(k.width()) + " is outside [1, " + std::to_string(max_px) + "]");
  if (k.height() == 0 || k.height() > static_cast<uint32_t>(max_px))
    throw protocol::FieldError(field + ".height", std::to_string(k.height()) + " is outside [1, " + std::to_string(max_px) + "]");
  if (!std::isfinite(c.fx) || c.fx <= 0) throw protocol::FieldError(field + ".fx", "must be a positive focal length in pixels");
  if (!std::isfinite(c.fy) || c.fy <= 0) throw protocol::FieldError(field + ".fy", "must be a positive focal length in pixels");
  if (!std::isfinite(c.cx) || c.cx < 0 || c.cx > static_cast<float>(c.width))
    throw protocol::FieldError(field + ".cx", "principal point must lie inside the image");
  if (!std::isfinite(c.cy) || c.cy < 0 || c.cy > static_cast<float>(c.height))
    throw protocol::FieldError(field + ".cy", "principal point must lie inside the image");
  return c;
}

FrameInput frame_from_wire(const wire::RgbdFrame& f, const std::string& field, const protocol::ImageLimits& limits) {
  FrameInput in;
  in.step = f.step();
  in.rgb = protocol::decode_rgb(f.rgb(), field + ".rgb", limits);
  in.depth_m = protocol::decode_depth(f.depth(), field + ".depth", limits);
  if (in.depth_m.size() != in.rgb.size())
    throw protocol::FieldError(field + (in.depth_m.cols != in.rgb.cols ? ".depth.width" : ".depth.height"), "depth is " + std::to_string(in.depth_m.cols) + "x" +
                                                           std::to_string(in.depth_m.rows) + " but rgb is " +
                                                           std::to_string(in.rgb.cols) + "x" + std::to_string(in.rgb.rows));
  in.T_world_cam = protocol::pose_from_wire(f.T_world_cam(), field + ".T_world_cam");
  in.timestamp_ns = f.timestamp_ns();
  return in;
}

wire::Box3 box_to_wire(const Eigen::Vector3f& c, const Eigen::Vector3f& s) {
  wire::Box3 b;
  b.center({c.x(), c.y(), c.z()});
  b.size({s.x(), s.y(), s.z()});
  return b;
}

Task task_of(wire::RequestKind k, const wire::Request& r) {
  switch (k) {
    case wire::REQ_ACT:
    case wire::REQ_OBSERVE_ACT: return Task::nav;
    case wire::REQ_QA: return r.qa().situation().empty() ? Task::qa : Task::sqa;
    case wire::REQ_GROUND: return Task::ground;
    case wire::REQ_IMAGINE: return Task::imagine;
    default: return Task::qa;
  }
}

}  // namespace

Server::Server(const ServerConfig& config, EngineFactory factory)
    : config_(config), factory_(std::move(factory)), sessions_(config.session), scenes_(config.scene) {
  config_.validate();
  if (!config_.security_dir.empty()) {
    TransportSecurity sec;
    sec.identity = protocol::load_security_identity(config_.security_dir);
    if (sec.identity.role != "server")
      throw protocol::SecurityError("security: " + sec.identity.dir + "/identity.json: identity '" + sec.identity.name +
                                    "' is a " + sec.identity.role + "; insightmapd needs the server identity");
    sec.clients = protocol::load_access_list(config_.security_dir);
    security_ = std::move(sec);
  }
}

// Requests of one identity are told apart from another's with the same self-declared client_id:
// the scheduler's key (cancel, supersession) carries the identity.
namespace {
std::string scoped_client(const Peer& peer, const std::string& client_id) {
  return peer.identity.empty() ? client_id : peer.identity + "/" + client_id;
}
}  // namespace

std::shared_ptr<NavSession> Server::own_session(const std::string& id, const Peer& peer) const {
  auto s = sessions_.find(id);
  if (!s || s->owner() != peer.identity) return nullptr;
  return s;
}

Server::~Server() {
  if (transport_) transport_->stop();
  if (scheduler_owner_) scheduler_owner_->stop();
}

void Server::start() {
  health_ = wire::LOADING;
  if (!security_) {
    log_event("warn", "domain_open",
              {{"domain", config_.domain},
               {"message", "DDS security is off: any participant on this domain can read every robot's frames and "
                           "replies, act on or close any session, cancel any request and reload the model "
                           "(--security-dir DIR turns it on; docs/security.md)"}});
  } else {
    log_event("info", "security_on",
              {{"domain", config_.domain}, {"identity", security_->identity.name}, {"dir", security_->identity.dir},
               {"robots", security_->clients.robots}, {"admins", security_->clients.admins}});
  }
  if (config_.metrics_port >= 0)
    http_ = std::make_unique<MetricsHttpServer>(metrics_, config_.metrics_port, [this] {
      const auto h = health_.load();
      return std::string(h == wire::READY ? "READY" : h == wire::LOADING ? "LOADING" : "DRAINING");
    });
  // The transport answers while the engine loads: handshake and status say LOADING, model
  // requests are REJECTED with retry-after.
  transport_ = std::make_unique<DdsTransport>(
      protocol::qos_set(config_.qos), config_.domain,
      [this](wire::Request&& r, const Peer& peer, bool overloaded) { handle(std::move(r), peer, overloaded); },
      config_.endpoint_threads, 256, 1024, security_);
  transport_->start();
  const auto t0 = Clock::now();
  auto engine = factory_(config_, config_.checkpoint);
  scheduler_owner_ = std::make_unique<Scheduler>(std::move(engine), config_.scheduler, metrics_);
  scheduler_owner_->start();
  // Publication: endpoint threads see either null or the started scheduler (never a half-built
  // unique_ptr); READY follows, so a request that passed the READY gate finds it non-null.
  scheduler_.store(scheduler_owner_.get(), std::memory_order_release);
  metrics_.set("insightmap_model_load_seconds", "", ms_since(t0) / 1e3);
  health_ = wire::READY;
  const auto m = scheduler_owner_->model();
  log_event("info", "ready",
            {{"domain", config_.domain}, {"qos", config_.qos}, {"metrics_port", metrics_port()},
             {"checkpoint", m.checkpoint}, {"model", m.name}, {"parameters", m.num_parameters},
             {"trained", m.trained}, {"load_ms", ms_since(t0)}});
}

int Server::metrics_port() const { return http_ ? http_->port() : -1; }

Clock::time_point Server::last_request() const {
  return Clock::time_point(std::chrono::nanoseconds(last_request_ns_.load()));
}

void Server::drain() {
  health_ = wire::DRAINING;
  Scheduler* sched = scheduler();
  log_event("info", "draining", {{"queued_interactive", sched ? sched->stats().queued[0] : 0},
                                 {"queued_batch", sched ? sched->stats().queued[1] : 0}});
  if (sched && !sched->drain(std::chrono::milliseconds(config_.drain_timeout_ms))) {
    const auto left = sched->stats();
    log_event("warn", "drain_timeout", {{"drain_timeout_ms", config_.drain_timeout_ms},
                                        {"queued", left.queued[0] + left.queued[1]},
                                        {"active", left.active}});
  }
  if (transport_) transport_->stop();
  if (sched) sched->stop();
  log_event("info", "drained", {{"replies", replies_.load()}});
}

void Server::tick() {
  const auto n = sessions_.expire_idle();
  if (n) log_event("info", "sessions_expired", {{"count", n}});
  metrics_.set("insightmap_sessions", "", static_cast<double>(sessions_.size()));
  metrics_.set("insightmap_scenes", "", static_cast<double>(scenes_.size()));
  metrics_.set("insightmap_scenes_evicted_total", "", static_cast<double>(scenes_.evicted()));
  if (transport_)
    metrics_.set("insightmap_replies_dropped_total", "", static_cast<double>(transport_->replies_dropped()));
  metrics_.set("insightmap_health", "", static_cast<double>(health_.load()));
}

wire::ModelInfo Server::model_info() const {
  wire::ModelInfo info;
  Scheduler* sched = scheduler();
  if (!sched) return info;
  const auto m = sched->model();
  info.checkpoint(m.checkpoint);
  info.name(m.name);
  info.hidden_size(static_cast<uint32_t>(m.hidden_size));
  info.num_layers(static_cast<uint32_t>(m.num_layers));
  info.vocab_size(static_cast<uint32_t>(m.vocab_size));
  info.num_parameters(m.num_parameters);
  info.trained(m.trained);
  return info;
}

void Server::reply(wire::Reply& r, const wire::Request& req, const Peer& peer, Clock::time_point received) {
  r.protocol_version(wire::WIRE_PROTOCOL_VERSION);
  r.client_id(req.id().client_id());
  r.seq(req.id().seq());
  r.kind(req.kind());
  r.timings().total_ms(static_cast<float>(ms_since(received)));
  transport_->send(peer, r);
  ++replies_;
  if (req.kind() != wire::REQ_STATUS && req.kind() != wire::REQ_HANDSHAKE) ++counted_replies_;
  metrics_.observe("insightmap_stage_seconds", "stage=\"total\"", ms_since(received) / 1e3);
  metrics_.add("insightmap_replies_total", "error=\"" + protocol::to_string(r.error()) + "\"");
}

void Server::reply_error(const wire::Request& req, const Peer& peer, Clock::time_point received, wire::ErrorCode code,
                         const std::string& field, const std::string& message, std::uint32_t retry_after_ms) {
  wire::Reply r;
  r.error(code);
  r.error_field(field);
  r.error_message(message);
  r.retry_after_ms(retry_after_ms);
  log_event(code == wire::INTERNAL ? "error" : "info", "request_error",
            {{"client", req.id().client_id()}, {"seq", req.id().seq()}, {"kind", protocol::to_string(req.kind())},
             {"error", protocol::to_string(code)}, {"field", field}, {"message", message}});
  reply(r, req, peer, received);
}

void Server::handle(wire::Request&& req, const Peer& peer, bool overloaded) {
  const auto t0 = Clock::now();
  last_request_ns_ = std::chrono::duration_cast<std::chrono::nanoseconds>(t0.time_since_epoch()).count();
  if (req.id().client_id().empty()) {
    // Nobody can receive an answer addressed to no one; count and drop.
    metrics_.add("insightmap_dropped_total", "reason=\"no_client_id\"");
    log_event("warn", "request_without_client_id", {{"seq", req.id().seq()}});
    return;
  }
  if (overloaded) {
    reply_error(req, peer, t0, wire::REJECTED, "", "endpoint queue is full", config_.scheduler.retry_after_ms);
    return;
  }
  try {
    if (req.protocol_version() != wire::WIRE_PROTOCOL_VERSION)
      throw protocol::FieldError("protocol_version", "client speaks " + std::to_string(req.protocol_version()) +
                                                         ", this server speaks " +
                                                         std::to_string(wire::WIRE_PROTOCOL_VERSION));
    if (req.priority() != wire::PRIO_INTERACTIVE && req.priority() != wire::PRIO_BATCH)
      throw protocol::FieldError("priority", std::to_string(req.priority()) + " is not PRIO_INTERACTIVE or PRIO_BATCH");
    if (req.deadline_ms() > static_cast<std::uint32_t>(config_.max_deadline_ms))
      throw protocol::FieldError("deadline_ms", std::to_string(req.deadline_ms()) + " exceeds the limit " +
                                                    std::to_string(config_.max_deadline_ms) + " (max_deadline_ms)");
    // With security on, what changes the server for everyone needs an admin identity.
    if (security_ && !peer.admin && (req.kind() == wire::REQ_RELOAD || req.kind() == wire::REQ_UPLOAD_SCENE))
      throw protocol::FieldError("kind", protocol::to_string(req.kind()) + " needs an admin identity; '" + peer.identity +
                                             "' is not one (access.json)");
    const bool model_kind = req.kind() == wire::REQ_ACT || req.kind() == wire::REQ_OBSERVE_ACT ||
                            req.kind() == wire::REQ_QA || req.kind() == wire::REQ_GROUND ||
                            req.kind() == wire::REQ_IMAGINE || req.kind() == wire::REQ_RELOAD;
    // Everything that reaches the scheduler is behind this gate: model work and reload need READY;
    // cancel needs the published scheduler (during LOADING nothing can be queued and the scheduler
    // does not exist yet; while DRAINING, cancelling queued work is still allowed).
    const bool gated = model_kind ? health_.load() != wire::READY
                                  : req.kind() == wire::REQ_CANCEL && scheduler() == nullptr;
    if (gated) {
      reply_error(req, peer, t0, wire::REJECTED, "",
                  health_.load() == wire::LOADING ? "server is loading the model" : "server is draining",
                  config_.scheduler.retry_after_ms * 4);
      return;
    }
    switch (req.kind()) {
      case wire::REQ_HANDSHAKE: {
        wire::Reply r;
        auto& h = r.handshake();
        h.server_protocol_version(wire::WIRE_PROTOCOL_VERSION);
        h.server_version("insightmapd 0.1.0");
        h.tasks({"nav", "qa", "sqa", "ground", "imagine"});
        h.encodings({wire::ENC_JPEG, wire::ENC_PNG, wire::ENC_RAW_RGB8, wire::ENC_RAW_DEPTH_F32, wire::ENC_RAW_DEPTH_U16MM});
        h.limits().max_image_width(static_cast<uint32_t>(config_.max_image_px));
        h.limits().max_image_height(static_cast<uint32_t>(config_.max_image_px));
        h.limits().max_message_bytes(8u << 20);  // the shared-memory segment of localhost.xml
        h.limits().max_queue(static_cast<uint32_t>(config_.scheduler.max_queue));
        h.limits().max_sessions(static_cast<uint32_t>(config_.session.max_sessions));
        h.limits().max_scene_views(static_cast<uint32_t>(config_.scene.max_upload_views));
        h.limits().default_deadline_ms(static_cast<uint32_t>(config_.default_deadline_ms));
        h.model(model_info());
        reply(r, req, peer, t0);
        return;
      }
      case wire::REQ_STATUS: on_status(req, peer, t0); return;
      case wire::REQ_OPEN_SESSION: on_open(req, peer, t0); return;
      case wire::REQ_OBSERVE: on_observe(req, peer, t0, false); return;
      case wire::REQ_OBSERVE_ACT: on_observe(req, peer, t0, true); return;
      case wire::REQ_CLOSE_SESSION: {
        if (!own_session(req.close_session().session_id(), peer) ||
            !sessions_.close(req.close_session().session_id())) {
          reply_error(req, peer, t0, wire::NOT_FOUND, "close_session.session_id",
                      "no session '" + req.close_session().session_id() + "'");
          return;
        }
        wire::Reply r;
        r.session().session_id(req.close_session().session_id());
        reply(r, req, peer, t0);
        return;
      }
      case wire::REQ_UPLOAD_SCENE: on_upload(req, peer, t0); return;
      case wire::REQ_ACT:
      case wire::REQ_QA:
      case wire::REQ_GROUND:
      case wire::REQ_IMAGINE: {
        Job job;
        job.request.task = task_of(req.kind(), req);
        if (req.kind() == wire::REQ_ACT || req.kind() == wire::REQ_IMAGINE) {
          const auto& sid = req.kind() == wire::REQ_ACT ? req.act().session_id() : req.imagine().session_id();
          const std::string field = req.kind() == wire::REQ_ACT ? "act.session_id" : "imagine.session_id";
          auto s = own_session(sid, peer);
          if (!s) {
            reply_error(req, peer, t0, wire::NOT_FOUND, field, "no session '" + sid + "'");
            return;
          }
          s->touch();
          job.request.nav = s->snapshot();
          if (req.kind() == wire::REQ_ACT) job.latest_only_key = sid;
          if (req.kind() == wire::REQ_IMAGINE) {
            check_text(req.imagine().action_text(), "imagine.action_text", false, 200);
            job.request.text = req.imagine().action_text();
            job.request.want_map = true;
          }
        } else if (req.kind() == wire::REQ_QA) {
          const auto& q = req.qa();
          check_text(q.question(), "qa.question", true);
          check_text(q.situation(), "qa.situation", false);
          job.request.scene = scenes_.find(q.scene_id());
          if (!job.request.scene) {
            reply_error(req, peer, t0, wire::NOT_FOUND, "qa.scene_id", "no scene '" + q.scene_id() + "' (never uploaded, or evicted; upload it again)");
            return;
          }
          job.request.text = q.question();
          job.request.situation = q.situation();
        } else {
          const auto& g = req.ground();
          check_text(g.description(), "ground.description", true);
          if (g.proposals_world().size() > config_.scene.max_proposals)
            throw protocol::FieldError("ground.proposals_world",
                                       std::to_string(g.proposals_world().size()) + " proposals; the limit is " +
                                           std::to_string(config_.scene.max_proposals) + " (scene.max_proposals)");
          job.request.scene = scenes_.find(g.scene_id());
          if (!job.request.scene) {
            reply_error(req, peer, t0, wire::NOT_FOUND, "ground.scene_id", "no scene '" + g.scene_id() + "' (never uploaded, or evicted; upload it again)");
            return;
          }
          job.request.text = g.description();
          job.request.want_map = g.return_map();
          for (std::size_t i = 0; i < g.proposals_world().size(); ++i) {
            const auto& b = g.proposals_world()[i];
            BoxWorld w;
            for (int a = 0; a < 3; ++a) {
              w.center[a] = b.center()[static_cast<size_t>(a)];
              w.size[a] = b.size()[static_cast<size_t>(a)];
            }
            const std::string f = "ground.proposals_world[" + std::to_string(i) + "]";
            if (!w.center.allFinite()) throw protocol::FieldError(f + ".center", "is not finite");
            if (!w.size.allFinite() || (w.size.array() <= 0.0f).any())
              throw protocol::FieldError(f + ".size", "extents must be finite and positive (metres)");
            job.request.proposals.push_back(w);
          }
        }
        submit(req, peer, t0, std::move(job), ms_since(t0), 0.0);
        return;
      }
      case wire::REQ_CANCEL: {
        if (!scheduler()->cancel({scoped_client(peer, req.id().client_id()), req.cancel().seq()})) {
          reply_error(req, peer, t0, wire::NOT_FOUND, "cancel.seq",
                      "request " + std::to_string(req.cancel().seq()) + " of this client is not queued or running");
          return;
        }
        wire::Reply r;
        reply(r, req, peer, t0);
        return;
      }
      case wire::REQ_RELOAD: {
        const std::string dir = req.reload().checkpoint_dir().empty() ? config_.checkpoint : req.reload().checkpoint_dir();
        check_reload_dir(config_, dir);
        auto keep = std::make_shared<wire::Request>(req);
        // A reload only reads: the factory sees no random_init, so it can never write a checkpoint.
        ServerConfig load_config = config_;
        load_config.random_init.clear();
        scheduler()->reload([this, load_config, dir] { return factory_(load_config, dir); },
                           [this, keep, t0, peer](const std::string& error) {
                             if (!error.empty()) {
                               reply_error(*keep, peer, t0, wire::INTERNAL, "reload.checkpoint_dir", error);
                               return;
                             }
                             on_status(*keep, peer, t0);
                           });
        return;
      }
    }
    throw protocol::FieldError("kind", std::to_string(static_cast<int>(req.kind())) + " is not a known RequestKind");
  } catch (const protocol::FieldError& e) {
    reply_error(req, peer, t0, wire::INVALID_ARGUMENT, e.field, e.what());
  } catch (const std::invalid_argument& e) {
    reply_error(req, peer, t0, wire::INVALID_ARGUMENT, field_of(e.what(), req.kind()), e.what());
  } catch (const std::exception& e) {
    reply_error(req, peer, t0, wire::INTERNAL, "", e.what());
  }
}

void Server::on_status(const wire::Request& req, const Peer& peer, Clock::time_point t0) {
  tick();
  wire::Reply r;
  auto& s = r.status();
  s.health(health_.load());
  s.sessions(static_cast<uint32_t>(sessions_.size()));
  s.scenes(static_cast<uint32_t>(scenes_.size()));
  s.model(model_info());
  if (Scheduler* sched = scheduler()) {
    const auto st = sched->stats();
    for (int p = 0; p < kNumPriorities; ++p) {
      wire::QueueDepth q;
      q.name(p == 0 ? "interactive" : "batch");
      q.depth(static_cast<uint32_t>(st.queued[p]));
      q.capacity(static_cast<uint32_t>(st.capacity));
      s.queues().push_back(q);
    }
    s.prefill_tokens_total(st.prefill_tokens);
    s.cached_prefix_tokens_total(st.cached_prefix_tokens);
    s.decode_tokens_total(st.decode_tokens);
    s.prefix_builds_total(st.prefix_builds);
    s.tokens_per_second(st.tokens_per_second);
  }
  for (const auto& [name, value] : metrics_.flatten()) {
    wire::Counter c;
    c.name(name);
    c.value(value);
    s.counters().push_back(c);
  }
  reply(r, req, peer, t0);
}

void Server::on_open(const wire::Request& req, const Peer& peer, Clock::time_point t0) {
  const auto& o = req.open_session();
  if (!o.resume_session_id().empty()) {
    auto s = own_session(o.resume_session_id(), peer);
    if (!s) {
      reply_error(req, peer, t0, wire::NOT_FOUND, "open_session.resume_session_id",
                  sessions_.from_earlier_boot(o.resume_session_id())
                      ? "server restarted; open a new session ('" + o.resume_session_id() + "' was issued before it)"
                      : "no session '" + o.resume_session_id() + "' (closed or expired)");
      return;
    }
    s->touch();
    wire::Reply r;
    r.session().session_id(s->id());
    r.session().steps(s->steps());
    r.session().resumed(true);
    reply(r, req, peer, t0);
    return;
  }
  check_text(o.instruction(), "open_session.instruction", true);
  if (o.options().max_steps() > config_.session.max_steps)
    throw protocol::FieldError("open_session.options.max_steps",
                               std::to_string(o.options().max_steps()) + " exceeds the limit " +
                                   std::to_string(config_.session.max_steps) + " (session.max_steps)");
  if (o.options().idle_timeout_ms() > static_cast<std::uint32_t>(config_.session.idle_timeout_ms))
    throw protocol::FieldError("open_session.options.idle_timeout_ms",
                               std::to_string(o.options().idle_timeout_ms()) + " exceeds the limit " +
                                   std::to_string(config_.session.idle_timeout_ms) + " (session.idle_timeout_ms)");
  const auto cam = camera_from_wire(o.intrinsics(), "open_session.intrinsics", config_.max_image_px);
  std::shared_ptr<NavSession> s;
  try {
    s = sessions_.open(o.instruction(), cam, o.options().max_steps(), static_cast<int>(o.options().idle_timeout_ms()),
                       o.options().return_map(), peer.identity);
  } catch (const std::runtime_error& e) {
    reply_error(req, peer, t0, wire::REJECTED, "", e.what(), config_.scheduler.retry_after_ms * 4);
    return;
  }
  metrics_.set("insightmap_sessions", "", static_cast<double>(sessions_.size()));
  log_event("info", "session_opened",
            {{"session", s->id()}, {"client", req.id().client_id()}, {"identity", peer.identity}});
  wire::Reply r;
  r.session().session_id(s->id());
  reply(r, req, peer, t0);
}

void Server::on_observe(const wire::Request& req, const Peer& peer, Clock::time_point t0, bool then_act) {
  const auto& o = req.observe();
  auto s = own_session(o.session_id(), peer);
  if (!s) {
    reply_error(req, peer, t0, wire::NOT_FOUND, "observe.session_id", "no session '" + o.session_id() + "'");
    return;
  }
  protocol::ImageLimits limits{config_.max_image_px, config_.max_image_px};
  const FrameInput frame = frame_from_wire(o.frame(), "observe.frame", limits);
  const double decode_ms = ms_since(t0);
  metrics_.observe("insightmap_stage_seconds", "stage=\"decode_input\"", decode_ms / 1e3);
  const double cpu0 = process_cpu_seconds();
  const double memory_ms = s->observe(frame);
  metrics_.add("insightmap_stage_cpu_seconds_total", "stage=\"spatial\"", process_cpu_seconds() - cpu0);
  metrics_.observe("insightmap_stage_seconds", "stage=\"memory\"", memory_ms / 1e3);
  if (!then_act) {
    wire::Reply r;
    r.observe().session_id(s->id());
    r.observe().step(frame.step);
    r.observe().history_views(static_cast<uint32_t>(s->history_views()));
    r.timings().decode_input_ms(static_cast<float>(decode_ms));
    r.timings().memory_ms(static_cast<float>(memory_ms));
    reply(r, req, peer, t0);
    return;
  }
  if (health_.load() != wire::READY) {
    reply_error(req, peer, t0, wire::REJECTED, "", "server is not READY", config_.scheduler.retry_after_ms * 4);
    return;
  }
  Job job;
  job.request.task = Task::nav;
  job.request.nav = s->snapshot();
  job.latest_only_key = s->id();
  submit(req, peer, t0, std::move(job), decode_ms, memory_ms);
}

void Server::on_upload(const wire::Request& req, const Peer& peer, Clock::time_point t0) {
  const auto& u = req.upload_scene();
  std::shared_ptr<const SceneData> scene;
  protocol::ImageLimits limits{config_.max_image_px, config_.max_image_px};
  try {
    if (!u.scene_name().empty()) {
      if (!u.views().empty())
        throw protocol::FieldError("upload_scene.scene_name", "give either views or a scene name, not both");
      scene = scenes_.add_named(u.scene_name());
    } else {
      if (u.views().empty()) throw protocol::FieldError("upload_scene.views", "no views and no scene_name");
      if (u.views().size() > config_.scene.max_upload_views)
        throw protocol::FieldError("upload_scene.views", std::to_string(u.views().size()) + " views; the limit is " +
                                                             std::to_string(config_.scene.max_upload_views) +
                                                             " (scene.max_upload_views)");
      std::vector<SceneViewInput> views;
      for (std::size_t i = 0; i < u.views().size(); ++i) {
        const auto& v = u.views()[i];
        const std::string f = "upload_scene.views[" + std::to_string(i) + "]";
        SceneViewInput in;
        in.camera = camera_from_wire(v.intrinsics(), f + ".intrinsics", config_.max_image_px);
        in.rgb = protocol::decode_rgb(v.rgb(), f + ".rgb", limits);
        in.depth_m = protocol::decode_depth(v.depth(), f + ".depth", limits);
        if (in.rgb.cols != in.camera.width || in.rgb.rows != in.camera.height || in.depth_m.size() != in.rgb.size())
          throw protocol::FieldError(f + (in.rgb.cols != in.camera.width     ? ".rgb.width"
                                          : in.rgb.rows != in.camera.height ? ".rgb.height"
                                          : in.depth_m.cols != in.rgb.cols  ? ".depth.width"
                                                                            : ".depth.height"),
                                     "rgb " + std::to_string(in.rgb.cols) + "x" +
                                                           std::to_string(in.rgb.rows) + ", depth " +
                                                           std::to_string(in.depth_m.cols) + "x" +
                                                           std::to_string(in.depth_m.rows) + " and intrinsics " +
                                                           std::to_string(in.camera.width) + "x" +
                                                           std::to_string(in.camera.height) + " must agree");
        in.T_world_cam = protocol::pose_from_wire(v.T_world_cam(), f + ".T_world_cam");
        views.push_back(std::move(in));
      }
      scene = scenes_.add(std::move(views));
    }
  } catch (const std::runtime_error& e) {
    reply_error(req, peer, t0, wire::REJECTED, "", e.what(), config_.scheduler.retry_after_ms * 4);
    return;
  }
  metrics_.set("insightmap_scenes", "", static_cast<double>(scenes_.size()));
  log_event("info", "scene_added", {{"scene", scene->id}, {"views", scene->views.size()}, {"input_views", scene->input_views}});
  wire::Reply r;
  r.scene().scene_id(scene->id);
  r.scene().views_selected(static_cast<uint32_t>(scene->views.size()));
  r.timings().memory_ms(static_cast<float>(ms_since(t0)));
  reply(r, req, peer, t0);
}

void Server::submit(const wire::Request& req, const Peer& peer, Clock::time_point t0, Job job, double decode_ms,
                    double memory_ms) {
  job.key = {scoped_client(peer, req.id().client_id()), req.id().seq()};
  // Robot navigation is interactive whatever the client says; the rest uses the request's class.
  job.priority = job.request.task == Task::nav ? Priority::interactive
                 : req.priority() == wire::PRIO_INTERACTIVE ? Priority::interactive
                                                            : Priority::batch;
  job.received = t0;
  const auto deadline_ms = req.deadline_ms() ? req.deadline_ms() : static_cast<uint32_t>(config_.default_deadline_ms);
  job.deadline = t0 + std::chrono::milliseconds(deadline_ms);
  auto keep = std::make_shared<wire::Request>();
  // Only what the reply needs: id and kind (frames are large; do not hold them).
  keep->id(req.id());
  keep->kind(req.kind());
  keep->protocol_version(req.protocol_version());
  const auto snapshot = job.request.nav;
  const bool nav_map = snapshot && req.kind() != wire::REQ_IMAGINE;
  std::shared_ptr<NavSession> session = snapshot ? sessions_.find(snapshot->session_id) : nullptr;
  job.on_done = [this, keep, peer, t0, decode_ms, memory_ms, snapshot, nav_map, session](JobResult res) {
    static const wire::ErrorCode codes[] = {wire::OK,       wire::INVALID_ARGUMENT, wire::REJECTED, wire::EXPIRED,
                                            wire::SUPERSEDED, wire::CANCELLED,    wire::INTERNAL};
    const auto code = codes[static_cast<int>(res.outcome)];
    if (code != wire::OK) {
      reply_error(*keep, peer, t0, code, code == wire::INVALID_ARGUMENT ? field_of(res.message, keep->kind()) : "",
                  res.message, code == wire::REJECTED ? config_.scheduler.retry_after_ms : 0);
      return;
    }
    wire::Reply r;
    auto& t = r.timings();
    t.queue_ms(static_cast<float>(res.timings.queue_ms));
    t.decode_input_ms(static_cast<float>(decode_ms));
    t.memory_ms(static_cast<float>(memory_ms));
    t.prefill_ms(static_cast<float>(res.timings.prefill_ms));
    t.decode_ms(static_cast<float>(res.timings.decode_ms));
    t.flow_ms(static_cast<float>(res.timings.flow_ms));
    t.prefill_tokens(static_cast<uint32_t>(res.timings.prefill_tokens));
    t.cached_prefix_tokens(static_cast<uint32_t>(res.timings.cached_tokens));
    t.decode_tokens(static_cast<uint32_t>(res.timings.decode_tokens));
    t.batch_size(static_cast<uint32_t>(res.timings.batch_size));
    const auto& m = res.result;
    switch (keep->kind()) {
      case wire::REQ_ACT:
      case wire::REQ_OBSERVE_ACT: {
        auto& a = r.act();
        a.session_id(snapshot->session_id);
        a.step(snapshot->step);
        a.action(static_cast<wire::ActionType>(m.action));
        a.amount(m.amount);
        a.action_text(m.text);
        if (nav_map && session && session->return_map() && !snapshot->map_rgb.empty())
          a.map_image(protocol::encode_rgb(snapshot->map_rgb, wire::ENC_PNG));
        break;
      }
      case wire::REQ_QA: r.qa().answer(m.text); break;
      case wire::REQ_GROUND: {
        auto& g = r.ground();
        g.box_text(m.text);
        if (!m.box_ok) {
          reply_error(*keep, peer, t0, wire::INTERNAL, "", "the model's answer is not a box: '" + m.text + "'");
          return;
        }
        g.frame_index(static_cast<uint32_t>(m.frame_index));
        g.box_camera(box_to_wire(m.box_cam_center, m.box_cam_size));
        g.box_world(box_to_wire(m.box_world.center, m.box_world.size));
        g.refined(m.refined);
        g.proposal_index(m.proposal_index < 0 ? 0u : static_cast<uint32_t>(m.proposal_index));
        if (m.refined) g.refined_box_world(box_to_wire(m.refined_world.center, m.refined_world.size));
        if (!m.map_rgb.empty()) g.map_image(protocol::encode_rgb(m.map_rgb, wire::ENC_PNG));
        break;
      }
      case wire::REQ_IMAGINE:
        r.imagine().session_id(snapshot->session_id);
        r.imagine().action_text(m.text);
        if (!m.map_rgb.empty()) r.imagine().map_image(protocol::encode_rgb(m.map_rgb, wire::ENC_PNG));
        break;
      default: break;
    }
    reply(r, *keep, peer, t0);
  };
  const auto sr = scheduler()->submit(std::move(job));
  if (sr.status != SubmitStatus::accepted) {
    metrics_.add("insightmap_requests_total",
                 std::string("task=\"") + task_name(task_of(req.kind(), req)) + "\",outcome=\"rejected\"");
    reply_error(*keep, peer, t0, wire::REJECTED, "", sr.reason, sr.retry_after_ms);
  }
}

}  // namespace insightmap::server
