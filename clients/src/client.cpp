#include "insightmap/clients/client.hpp"

#include "insightmap/protocol/reply_filter.hpp"
#include "insightmap/wire/insightmapPubSubTypes.h"

#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/topic/ContentFilteredTopic.hpp>

#include <algorithm>
#include <random>
#include <sstream>
#include <thread>
#include <unistd.h>

namespace insightmap::clients {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;
using Clock = std::chrono::steady_clock;

void ClientOptions::validate() const {
  if (domain < 0 || domain > 232) throw std::invalid_argument("domain: " + std::to_string(domain) + " is not in 0-232");
  if (timeout.count() <= 0) throw std::invalid_argument("timeout: must be > 0 ms");
  if (retries < 0) throw std::invalid_argument("retries: " + std::to_string(retries) + " < 0");
  if (max_rejected_retries < 0) throw std::invalid_argument("max_rejected_retries: must be >= 0");
  if (discovery_timeout.count() <= 0) throw std::invalid_argument("discovery_timeout: must be > 0 ms");
  protocol::qos_set(qos);  // throws naming the unknown set
  if (!client_id.empty()) protocol::reply_filter_parameter(client_id);
}

wire::Request make_request(wire::RequestKind kind) {
  wire::Request r;
  r.protocol_version(wire::WIRE_PROTOCOL_VERSION);
  r.kind(kind);
  const bool nav = kind == wire::REQ_OPEN_SESSION || kind == wire::REQ_OBSERVE || kind == wire::REQ_ACT ||
                   kind == wire::REQ_OBSERVE_ACT || kind == wire::REQ_CLOSE_SESSION || kind == wire::REQ_IMAGINE;
  r.priority(nav ? wire::PRIO_INTERACTIVE : wire::PRIO_BATCH);
  return r;
}

std::string describe_error(const wire::Reply& r) {
  std::string s = protocol::to_string(r.error());
  if (!r.error_field().empty()) s += " " + r.error_field();
  if (!r.error_message().empty()) s += ": " + r.error_message();
  return s;
}

Client::Client(ClientOptions options) : options_(std::move(options)) {
  options_.validate();
  if (options_.client_id.empty()) {
    std::random_device rd;
    std::ostringstream id;
    id << options_.name << "-" << ::getpid() << "-" << std::hex << (static_cast<std::uint64_t>(rd()) << 16 ^ rd());
    options_.client_id = id.str();
    protocol::reply_filter_parameter(options_.client_id);  // the name must be a valid id prefix
  }
  if (!options_.security_dir.empty()) {
    security_ = protocol::load_security_identity(options_.security_dir);
    if (security_->role == "server")
      throw protocol::SecurityError("security: " + security_->dir + "/identity.json: '" + security_->name +
                                    "' is the server's identity; a client needs a robot or admin identity");
  }
  build_participant();
}

Client::~Client() = default;

void Client::build_participant() {
  reply_reader_ = nullptr;
  request_writer_ = frames_writer_ = nullptr;
  participant_.reset();
  protocol::register_wire_type_objects();
  const auto qos = protocol::qos_set(options_.qos);
  protocol::load_qos_set(qos);
  participant_ = std::make_unique<protocol::Participant>(qos.xml_path, qos.participant, options_.domain,
                                                         security_ ? &*security_ : nullptr,
                                                         options_.participant_qos_hook);
  fdds::TypeSupport request_type(new wire::RequestPubSubType());
  fdds::TypeSupport reply_type(new wire::ReplyPubSubType());
  const std::string who = identity();
  auto* request_topic = participant_->topic(protocol::request_topic(who), request_type);
  auto* frames_topic = participant_->topic(protocol::frames_topic(who), request_type);
  auto* reply_topic = participant_->topic(protocol::reply_topic(who), reply_type);
  request_writer_ = participant_->writer(request_topic, qos.request_writer);
  frames_writer_ = participant_->writer(frames_topic, qos.frames_writer);
  auto* filtered = protocol::create_reply_filter_topic(participant_->get(), reply_topic, options_.client_id);
  reply_reader_ = participant_->subscriber()->create_datareader_with_profile(filtered, qos.reply_reader);
  if (!reply_reader_) throw protocol::DdsError("cannot create the reply reader for " + options_.client_id);
}

const ServerInfo& Client::server() const {
  if (!info_) throw std::logic_error("client " + options_.client_id + " is not connected (call connect())");
  return *info_;
}

const ServerInfo& Client::connect() {
  info_.reset();
  const auto deadline = Clock::now() + options_.discovery_timeout;
  auto left = [&] {
    return std::max(std::chrono::milliseconds(1),
                    std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()));
  };
  if (!protocol::wait_for_readers(request_writer_, 1, left()) || !protocol::wait_for_readers(frames_writer_, 1, left()))
    throw TimeoutError("no insightmapd found on DDS domain " + std::to_string(options_.domain) + " (QoS '" +
                       options_.qos + "'" + (security_ ? ", identity '" + security_->name + "'" : std::string()) +
                       ") within " + std::to_string(options_.discovery_timeout.count()) + " ms");
  // The server's reply writer may match our reader a little after its readers matched our writers;
  // the first handshake is retried (same id) until then.
  wire::Request hs = make_request(wire::REQ_HANDSHAKE);
  hs.handshake().client_name(options_.name);
  CallOptions co;
  co.throw_on_error = false;
  co.timeout = std::min(options_.timeout, std::chrono::milliseconds(2000));
  co.retries = static_cast<int>(std::max<long>(options_.retries, options_.discovery_timeout.count() / 2000));
  const wire::Reply r = call(hs, co);
  if (r.error() != wire::OK) {
    // A server of another version answers INVALID_ARGUMENT naming protocol_version.
    throw ProtocolError("handshake refused by the server: " + describe_error(r) + " (this client speaks protocol " +
                        std::to_string(options_.protocol_version) + ")");
  }
  const auto& h = r.handshake();
  if (h.server_protocol_version() != options_.protocol_version)
    throw ProtocolError("protocol version mismatch: server speaks " + std::to_string(h.server_protocol_version()) +
                        ", this client speaks " + std::to_string(options_.protocol_version));
  ServerInfo info;
  info.protocol_version = h.server_protocol_version();
  info.server_version = h.server_version();
  info.tasks = h.tasks();
  info.limits = h.limits();
  info.model = h.model();
  info_ = std::move(info);
  return *info_;
}

void Client::wait_ready(std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    const wire::StatusReply st = status();
    const wire::HealthState h = st.health();
    if (h == wire::READY) {
      // A handshake answered while LOADING carries no model yet: take the one now serving.
      if (info_) info_->model = st.model();
      return;
    }
    if (Clock::now() >= deadline)
      throw TimeoutError("server not READY within " + std::to_string(timeout.count()) + " ms (health " +
                         (h == wire::LOADING ? "LOADING" : "DRAINING") + ")");
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
}

const ServerInfo& Client::reconnect() {
  pending_.clear();
  build_participant();
  return connect();
}

void Client::pump(std::chrono::milliseconds timeout) {
  const auto ms = std::max<long long>(1, timeout.count());
  if (!reply_reader_->wait_for_unread_message(eprosima::fastrtps::Duration_t(
          static_cast<int32_t>(ms / 1000), static_cast<uint32_t>((ms % 1000) * 1000000))))
    return;
  for (;;) {
    wire::Reply r;
    fdds::SampleInfo info;
    if (reply_reader_->take_next_sample(&r, &info) != ReturnCode_t::RETCODE_OK) break;
    if (!info.valid_data) continue;
    // Defence in depth (the filter already passes only our id); then: one reply per seq.
    if (r.client_id() != options_.client_id || r.seq() == 0 || r.seq() >= next_seq_ || answered_.count(r.seq()) ||
        pending_.count(r.seq())) {
      ++duplicates_;
      continue;
    }
    pending_.emplace(r.seq(), std::move(r));
  }
}

std::optional<wire::Reply> Client::wait(std::uint64_t seq, Clock::time_point deadline) {
  for (;;) {
    if (auto it = pending_.find(seq); it != pending_.end()) {
      wire::Reply r = std::move(it->second);
      pending_.erase(it);
      answered_[seq] = true;
      // Keep the answered set bounded: seqs far below the current one cannot be retried any more.
      while (answered_.size() > 4096) answered_.erase(answered_.begin());
      return r;
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    if (left.count() <= 0) return std::nullopt;
    pump(std::min(left, std::chrono::milliseconds(50)));
  }
}

wire::Reply Client::call(wire::Request request, const CallOptions& co, CallStats* stats) {
  request.protocol_version(options_.protocol_version);
  request.id().client_id(options_.client_id);
  const std::uint64_t seq = next_seq_++;
  request.id().seq(seq);
  const auto timeout = co.timeout.value_or(options_.timeout);
  const int retries = co.retries.value_or(options_.retries);
  auto* writer = co.frames_topic ? frames_writer_ : request_writer_;
  CallStats st;
  const auto t0 = Clock::now();
  int timeouts = 0;
  for (;;) {
    ++st.attempts;
    if (drop_writes_ > 0) {
      --drop_writes_;  // simulated loss: nothing reaches DDS
    } else if (!writer->write(&request)) {
      throw protocol::DdsError("DDS write failed for " + protocol::to_string(request.kind()) + " seq " +
                               std::to_string(seq));
    }
    auto r = wait(seq, Clock::now() + timeout);
    if (!r) {
      if (++timeouts > retries)
        throw TimeoutError(options_.client_id + ": no reply to " + protocol::to_string(request.kind()) + " seq " +
                           std::to_string(seq) + " after " + std::to_string(st.attempts) + " attempt(s) of " +
                           std::to_string(timeout.count()) + " ms");
      // Same id again; the reply to the earlier copy, if it comes, is as good. Forget the seq as
      // answered so a late reply to it is still taken.
      continue;
    }
    if (r->error() == wire::REJECTED && st.rejected < options_.max_rejected_retries) {
      ++st.rejected;
      answered_.erase(seq);  // the retried copy gets its own reply under the same seq
      std::this_thread::sleep_for(std::chrono::milliseconds(std::clamp<std::uint32_t>(r->retry_after_ms(), 1, 1000)));
      continue;
    }
    st.round_trip_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    if (stats) *stats = st;
    if (co.throw_on_error && r->error() != wire::OK)
      throw ServerError(r->error(), r->error_field(), protocol::to_string(request.kind()) + ": " + describe_error(*r));
    return std::move(*r);
  }
}

wire::StatusReply Client::status() { return call(make_request(wire::REQ_STATUS)).status(); }

wire::SessionReply Client::open_session(const std::string& instruction, const wire::CameraIntrinsics& intrinsics,
                                        const wire::SessionOptions& session_options,
                                        const std::string& resume_session_id) {
  wire::Request r = make_request(wire::REQ_OPEN_SESSION);
  r.open_session().instruction(instruction);
  r.open_session().intrinsics(intrinsics);
  r.open_session().options(session_options);
  r.open_session().resume_session_id(resume_session_id);
  return call(r).session();
}

wire::SessionReply Client::close_session(const std::string& session_id) {
  wire::Request r = make_request(wire::REQ_CLOSE_SESSION);
  r.close_session().session_id(session_id);
  return call(r).session();
}

wire::ActReply Client::observe_act(const std::string& session_id, const wire::RgbdFrame& frame, wire::Reply* reply_out,
                                   CallStats* stats) {
  wire::Request r = make_request(wire::REQ_OBSERVE_ACT);
  r.observe().session_id(session_id);
  r.observe().frame(frame);
  CallOptions co;
  co.frames_topic = true;
  wire::Reply rep = call(std::move(r), co, stats);
  wire::ActReply a = rep.act();
  if (reply_out) *reply_out = std::move(rep);
  return a;
}

wire::ObserveReply Client::observe(const std::string& session_id, const wire::RgbdFrame& frame) {
  wire::Request r = make_request(wire::REQ_OBSERVE);
  r.observe().session_id(session_id);
  r.observe().frame(frame);
  CallOptions co;
  co.frames_topic = true;
  return call(std::move(r), co).observe();
}

wire::ActReply Client::act(const std::string& session_id, std::uint32_t step, wire::Reply* reply_out) {
  wire::Request r = make_request(wire::REQ_ACT);
  r.act().session_id(session_id);
  r.act().step(step);
  wire::Reply rep = call(r);
  wire::ActReply a = rep.act();
  if (reply_out) *reply_out = std::move(rep);
  return a;
}

wire::SceneReply Client::upload_scene(const std::string& scene_name) {
  wire::Request r = make_request(wire::REQ_UPLOAD_SCENE);
  r.upload_scene().scene_name(scene_name);
  return call(r).scene();
}

wire::SceneReply Client::upload_scene(const std::vector<wire::SceneView>& views) {
  wire::Request r = make_request(wire::REQ_UPLOAD_SCENE);
  r.upload_scene().views(views);
  return call(r).scene();
}

wire::QaReply Client::qa(const std::string& scene_id, const std::string& question, const std::string& situation,
                         wire::Reply* reply_out, CallStats* stats) {
  wire::Request r = make_request(wire::REQ_QA);
  r.qa().scene_id(scene_id);
  r.qa().question(question);
  r.qa().situation(situation);
  wire::Reply rep = call(r, {}, stats);
  wire::QaReply q = rep.qa();
  if (reply_out) *reply_out = std::move(rep);
  return q;
}

wire::GroundReply Client::ground(const std::string& scene_id, const std::string& description,
                                 const std::vector<wire::Box3>& proposals_world, wire::Reply* reply_out) {
  wire::Request r = make_request(wire::REQ_GROUND);
  r.ground().scene_id(scene_id);
  r.ground().description(description);
  r.ground().proposals_world(proposals_world);
  wire::Reply rep = call(r);
  wire::GroundReply g = rep.ground();
  if (reply_out) *reply_out = std::move(rep);
  return g;
}

}  // namespace insightmap::clients
