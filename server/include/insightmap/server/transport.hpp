// DDS transport of insightmapd: readers on insightmap/request and insightmap/frames, one writer on
// insightmap/reply, and a small pool of endpoint workers.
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
#include "insightmap/protocol/wire.hpp"
#include "insightmap/wire/insightmapPubSubTypes.h"

#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

namespace insightmap::server {

class DdsTransport {
 public:
  using Handler = std::function<void(wire::Request&& request, bool overloaded)>;
  // max_replies bounds each class of the reply queue (robot sessions / the others): past it the
  // oldest queued reply of that class is dropped, logged ("reply_dropped") and counted.
  DdsTransport(const protocol::QosSet& qos, int domain, Handler handler, int workers, std::size_t max_pending = 256,
               std::size_t max_replies = 1024);
  ~DdsTransport();  // stop()
  DdsTransport(const DdsTransport&) = delete;
  DdsTransport& operator=(const DdsTransport&) = delete;

  // Starts taking samples.
  void start();
  // Thread-safe, never blocks on the network: the reply is queued and written by the transport's
  // sender thread (so the scheduler thread never waits for a slow reader's acknowledgements).
  // Replies to robot sessions (observe / observe_act / act) are written before queued others.
  // A write the DDS writer refuses is logged ("reply_write_failed") and counted in send_failures().
  void send(wire::Reply reply);
  std::uint64_t send_failures() const { return send_failures_.load(); }
  std::uint64_t replies_dropped() const { return replies_dropped_.load(); }
  // Stops the reader threads (no new requests), finishes what the workers hold, joins them.
  void stop();
  std::uint64_t received() const { return received_.load(); }

 private:
  // A worker takes its robot-session requests before the others (each class in arrival order;
  // a session's requests are all of one class, so its frames stay in order).
  struct Worker {
    std::mutex mutex;
    std::condition_variable cv;
    std::deque<wire::Request> queue[2];  // [0] robot sessions, [1] everything else
    std::thread thread;
  };
  void read_loop(eprosima::fastdds::dds::DataReader* reader);
  void work_loop(Worker& w);
  void send_loop();

  Handler handler_;
  std::size_t max_pending_;
  std::size_t max_replies_;
  std::unique_ptr<protocol::Participant> participant_;
  eprosima::fastdds::dds::DataReader* request_reader_ = nullptr;
  eprosima::fastdds::dds::DataReader* frames_reader_ = nullptr;
  eprosima::fastdds::dds::DataWriter* reply_writer_ = nullptr;
  std::mutex send_mutex_;
  std::condition_variable send_cv_;
  std::deque<wire::Reply> send_queue_[2];  // [0] replies to robot sessions, [1] the others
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
