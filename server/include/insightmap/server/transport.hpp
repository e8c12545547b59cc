// DDS transport of insightmapd: readers on insightmap/request and insightmap/frames, one writer on
// insightmap/reply, and a small pool of endpoint workers. With DDS Security (docs/security.md) the
// same three per client identity X instead: insightmap/request/X, insightmap/frames/X and
// insightmap/reply/X, which access control lets only X (and the server) use; every request is
// handed on with the Peer whose reader took it, and its reply goes to that Peer's writer only.
//
// Samples are taken by two reader threads and handed to worker `hash(key) % workers`, where key
// is the session id for session requests and the client id otherwise, so one session's frames are
// processed in arrival order while different robots proceed in parallel. Robot-session requests
// and their replies go ahead of queued batch traffic (QA, grounding, uploads) in both the workers
// and the sender. A worker whose queue
// holds `max_pending` requests hands new ones to the handler with overloaded = true (the server
// answers REJECTED) instead of queueing without bound.
//
// Replies go to the keyed reply topic (key = client_id); clients read it through a
// content-filtered topic on their own client id (see docs/protocol.md, "Correlation").
#pragma once

#include "insightmap/protocol/dds.hpp"
#include "insightmap/protocol/security.hpp"
#include "insightmap/protocol/wire.hpp"
#include "insightmap/wire/insightmapPubSubTypes.h"

#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace insightmap::server {

// Who sent a request. identity: the authenticated client identity whose topics it came on; ""
// when security is off (the open domain: anyone may be anyone). admin: that identity is one of
// access.json's admins (RELOAD and UPLOAD_SCENE need it when security is on).
struct Peer {
  std::string identity;
  bool admin = false;
};

// The server's side of DDS Security: its own identity and the client identities it serves.
struct TransportSecurity {
  protocol::SecurityIdentity identity;
  protocol::AccessList clients;
};

class DdsTransport {
 public:
  using Handler = std::function<void(wire::Request&& request, const Peer& peer, bool overloaded)>;
  // max_replies bounds each class of the reply queue (robot sessions / the others): past it the
  // oldest queued reply of that class is dropped, logged ("reply_dropped") and counted.
  // security: nullopt = the open domain's three shared topics; else a secure participant with
  // the three topics of every client identity of `security->clients`.
  DdsTransport(const protocol::QosSet& qos, int domain, Handler handler, int workers, std::size_t max_pending = 256,
               std::size_t max_replies = 1024, const std::optional<TransportSecurity>& security = std::nullopt);
  ~DdsTransport();  // stop()
  DdsTransport(const DdsTransport&) = delete;
  DdsTransport& operator=(const DdsTransport&) = delete;

  // Starts taking samples.
  void start();
  // Thread-safe, never blocks on the network: the reply is queued and written by the transport's
  // sender thread (so the scheduler thread never waits for a slow reader's acknowledgements).
  // Replies to robot sessions (observe / observe_act / act) are written before queued others.
  // A write the DDS writer refuses is logged ("reply_write_failed") and counted in send_failures().
  // The reply goes on `to`'s reply topic (with security: only that identity can read it).
  void send(const Peer& to, wire::Reply reply);
  std::uint64_t send_failures() const { return send_failures_.load(); }
  std::uint64_t replies_dropped() const { return replies_dropped_.load(); }
  // Stops the reader threads (no new requests), finishes what the workers hold, joins them.
  void stop();
  std::uint64_t received() const { return received_.load(); }

 private:
  // A worker takes its robot-session requests before the others (each class in arrival order;
  // a session's requests are all of one class, so its frames stay in order).
  struct Inbound {
    wire::Request request;
    const Peer* peer = nullptr;  // points into endpoints_ (never changes after construction)
  };
  struct Worker {
    std::mutex mutex;
    std::condition_variable cv;
    std::deque<Inbound> queue[2];  // [0] robot sessions, [1] everything else
    std::thread thread;
  };
  // One client identity's topics (one entry, identity "", on the open domain).
  struct Endpoint {
    Peer peer;
    eprosima::fastdds::dds::DataReader* request_reader = nullptr;
    eprosima::fastdds::dds::DataReader* frames_reader = nullptr;
    eprosima::fastdds::dds::DataWriter* reply_writer = nullptr;
  };
  struct Outbound {
    std::string identity;
    wire::Reply reply;
  };
  void read_loop(eprosima::fastdds::dds::DataReader* reader, const Peer* peer);
  void work_loop(Worker& w);
  void send_loop();

  Handler handler_;
  std::size_t max_pending_;
  std::size_t max_replies_;
  std::unique_ptr<protocol::Participant> participant_;
  std::vector<std::unique_ptr<Endpoint>> endpoints_;
  std::map<std::string, Endpoint*> by_identity_;
  std::mutex send_mutex_;
  std::condition_variable send_cv_;
  std::deque<Outbound> send_queue_[2];  // [0] replies to robot sessions, [1] the others
  bool sending_ = false;
  std::thread sender_;
  std::atomic<std::uint64_t> send_failures_{0};
  std::atomic<std::uint64_t> replies_dropped_{0};
  std::vector<std::unique_ptr<Worker>> workers_;
  std::vector<std::thread> readers_;
  std::atomic<bool> reading_{false}, working_{false};
  std::atomic<std::uint64_t> received_{0};
};

}  // namespace insightmap::server
