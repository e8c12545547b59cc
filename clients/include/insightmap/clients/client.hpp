// The InsightMap client library: one DDS participant talking to insightmapd (docs/clients.md).
//
// * Discovery: connect() waits until a server's readers on insightmap/request and
//   insightmap/frames matched this client (on the configured domain and QoS set), then handshakes
//   and checks the protocol version: a server speaking another version is a ProtocolError that
//   names both versions (so is a server that answers the handshake with an error).
// * Typed calls with timeouts: every call waits at most `timeout` per attempt for the reply.
// * Retries with idempotent request ids: an attempt that times out is resent with the SAME
//   (client_id, seq), up to `retries` times; the first reply to that seq wins and later duplicates
//   are dropped. REJECTED replies are retried after the server's retry_after_ms, again with the
//   same id. The server does not deduplicate ids (docs/clients.md, "Retries"): a resent observe
//   whose first copy did arrive is refused as a non-increasing frame step, which the robot treats
//   as "already fused" and follows with a plain act.
// * Security (docs/security.md): with `security_dir` (an identity folder of
//   scripts/dds-security-keys) the participant authenticates as that identity and talks on its own
//   topics insightmap/request/<identity>, insightmap/frames/<identity>, insightmap/reply/<identity>,
//   encrypted; the server sees its requests as that identity, whatever client_id they carry.
// * Reconnect and resume: reconnect() drops the participant and builds a new one with the same
//   client id (seq keeps increasing), then handshakes again; a session is re-attached with
//   open_session(..., resume_session_id).
//
// Not thread-safe: one Client per thread (the benchmark runs one per simulated robot).
#pragma once

#include "insightmap/protocol/dds.hpp"
#include "insightmap/protocol/security.hpp"
#include "insightmap/protocol/wire.hpp"

#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace insightmap::clients {

// A reply with error != OK (the call itself worked). `code` is the server's ErrorCode.
struct ServerError : std::runtime_error {
  ServerError(wire::ErrorCode c, std::string fld, const std::string& what)
      : std::runtime_error(what), code(c), field(std::move(fld)) {}
  wire::ErrorCode code;
  std::string field;
};
// No reply within the timeout after every retry, or no server discovered in time.
struct TimeoutError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// The server speaks another protocol version, or the handshake failed.
struct ProtocolError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct ClientOptions {
  int domain = 0;                     // DDS domain id (0-232)
  std::string qos = "localhost";      // protocol::qos_set name: localhost | robot_wifi
  std::string name = "insightmap-client";  // handshake client_name; prefix of the generated id
  std::string client_id;              // empty: "<name>-<pid>-<random hex>"
  std::chrono::milliseconds timeout{30000};    // per attempt
  int retries = 2;                              // resends after a timeout (same id)
  int max_rejected_retries = 50;                // resends after REJECTED (same id)
  std::chrono::milliseconds discovery_timeout{30000};
  // DDS Security: this client's identity folder (role robot or admin); "" = the open domain.
  std::string security_dir;
  // Test hook: changes the participant's QoS before it is created (e.g. a recording transport).
  protocol::ParticipantQosHook participant_qos_hook;
  // Version written into every request; only tests (a client of another version) change it.
  std::uint32_t protocol_version = wire::WIRE_PROTOCOL_VERSION;
  // Throws std::invalid_argument naming the bad field.
  void validate() const;
};

// What the handshake told us.
struct ServerInfo {
  std::uint32_t protocol_version = 0;
  std::string server_version;
  std::vector<std::string> tasks;
  wire::ServerLimits limits;
  wire::ModelInfo model;
};

// Per-call settings beyond the client's defaults.
struct CallOptions {
  bool frames_topic = false;          // send on insightmap/frames (observe / observe_act)
  std::optional<std::chrono::milliseconds> timeout;  // per attempt; default ClientOptions::timeout
  std::optional<int> retries;
  bool throw_on_error = true;         // false: return error replies instead of throwing ServerError
};

// Client-side measurements of one call.
struct CallStats {
  double round_trip_ms = 0;           // first write -> reply taken (the winning attempt's reply)
  int attempts = 0;                   // writes of the same id
  int rejected = 0;                   // REJECTED replies that were retried
};

class Client {
 public:
  explicit Client(ClientOptions options);
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  const std::string& id() const { return options_.client_id; }
  // The authenticated identity ("" without security_dir).
  std::string identity() const { return security_ ? security_->name : std::string(); }
  const ClientOptions& options() const { return options_; }

  // Waits for a matched server (discovery_timeout), handshakes, checks the version.
  // Throws TimeoutError (no server) or ProtocolError (version mismatch / handshake error).
  const ServerInfo& connect();
  bool connected() const { return info_.has_value(); }
  const ServerInfo& server() const;
  // Polls status until the server reports READY (it answers handshakes while LOADING a model),
  // then sets server().model to the model it serves; throws TimeoutError after `timeout`, naming
  // the last health state seen.
  void wait_ready(std::chrono::milliseconds timeout);
  // New participant (same client id), then connect() again.
  const ServerInfo& reconnect();

  // Fills protocol_version (when 0), id and priority defaults, then sends with retries.
  // `stats` (may be null) receives the call's measurements.
  wire::Reply call(wire::Request request, const CallOptions& call = {}, CallStats* stats = nullptr);

  // ---- typed calls (throw ServerError on error replies) ----
  wire::StatusReply status();
  wire::SessionReply open_session(const std::string& instruction, const wire::CameraIntrinsics& intrinsics,
                                  const wire::SessionOptions& session_options = {},
                                  const std::string& resume_session_id = "");
  wire::SessionReply close_session(const std::string& session_id);
  // Observe + act in one round trip (frames topic). `reply_out` (may be null) gets the whole reply
  // (timings); `stats` the client-side figures.
  wire::ActReply observe_act(const std::string& session_id, const wire::RgbdFrame& frame,
                             wire::Reply* reply_out = nullptr, CallStats* stats = nullptr);
  wire::ObserveReply observe(const std::string& session_id, const wire::RgbdFrame& frame);
  wire::ActReply act(const std::string& session_id, std::uint32_t step, wire::Reply* reply_out = nullptr);
  wire::SceneReply upload_scene(const std::string& scene_name);
  wire::SceneReply upload_scene(const std::vector<wire::SceneView>& views);
  wire::QaReply qa(const std::string& scene_id, const std::string& question, const std::string& situation = "",
                   wire::Reply* reply_out = nullptr, CallStats* stats = nullptr);
  wire::GroundReply ground(const std::string& scene_id, const std::string& description,
                           const std::vector<wire::Box3>& proposals_world = {}, wire::Reply* reply_out = nullptr);

  // Replies that arrived for a seq already answered (retry duplicates) or never sent.
  std::size_t duplicate_replies() const { return duplicates_; }

  // Test hook: the next `n` writes are dropped before DDS (a lost request, so retries happen).
  void drop_next_writes(int n) { drop_writes_ = n; }

 private:
  void build_participant();
  void pump(std::chrono::milliseconds timeout);
  std::optional<wire::Reply> wait(std::uint64_t seq, std::chrono::steady_clock::time_point deadline);

  ClientOptions options_;
  std::optional<protocol::SecurityIdentity> security_;
  std::uint64_t next_seq_ = 1;
  std::optional<ServerInfo> info_;
  std::unique_ptr<protocol::Participant> participant_;
  eprosima::fastdds::dds::DataWriter* request_writer_ = nullptr;
  eprosima::fastdds::dds::DataWriter* frames_writer_ = nullptr;
  eprosima::fastdds::dds::DataReader* reply_reader_ = nullptr;
  std::map<std::uint64_t, wire::Reply> pending_;
  std::map<std::uint64_t, bool> answered_;  // seqs whose reply was handed out (bounded, see .cpp)
  std::size_t duplicates_ = 0;
  int drop_writes_ = 0;
};

// A request of `kind` with the protocol version set and the default priority of that kind
// (interactive for navigation, batch otherwise).
wire::Request make_request(wire::RequestKind kind);

// "ERROR_CODE field: message" of an error reply.
std::string describe_error(const wire::Reply& reply);

}  // namespace insightmap::clients
