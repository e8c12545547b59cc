#include "insightmap/server/transport.hpp"

#include "insightmap/protocol/reply_filter.hpp"
#include "insightmap/server/log.hpp"

#include <fastdds/dds/subscriber/SampleInfo.hpp>

#include <algorithm>
#include <functional>
#include <optional>

namespace insightmap::server {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;

DdsTransport::DdsTransport(const protocol::QosSet& qos, int domain, Handler handler, int workers,
                           std::size_t max_pending, std::size_t max_replies,
                           const std::optional<TransportSecurity>& security)
    : handler_(std::move(handler)), max_pending_(max_pending), max_replies_(std::max<std::size_t>(max_replies, 1)) {
  protocol::register_wire_type_objects();
  protocol::load_qos_set(qos);
  participant_ = std::make_unique<protocol::Participant>(qos.xml_path, qos.participant, domain,
                                                         security ? &security->identity : nullptr);
  // The writers evaluate each client's reply filter, so the participant must know the filter class.
  protocol::register_reply_filter(participant_->get());
  std::vector<Peer> peers;
  if (!security) {
    peers.push_back(Peer{});
  } else {
    for (const auto& r : security->clients.robots) peers.push_back(Peer{r, false});
    for (const auto& a : security->clients.admins) peers.push_back(Peer{a, true});
  }
  fdds::TypeSupport request_type(new wire::RequestPubSubType());
  fdds::TypeSupport reply_type(new wire::ReplyPubSubType());
  for (const auto& peer : peers) {
    if (by_identity_.count(peer.identity)) continue;  // listed twice: one set of endpoints
    auto e = std::make_unique<Endpoint>();
    e->peer = peer;
    e->request_reader = participant_->reader(participant_->topic(protocol::request_topic(peer.identity), request_type),
                                             qos.request_reader);
    e->frames_reader = participant_->reader(participant_->topic(protocol::frames_topic(peer.identity), request_type),
                                            qos.frames_reader);
    e->reply_writer = participant_->writer(participant_->topic(protocol::reply_topic(peer.identity), reply_type),
                                           qos.reply_writer);
    by_identity_[peer.identity] = e.get();
    endpoints_.push_back(std::move(e));
  }
  for (int i = 0; i < workers; ++i) workers_.push_back(std::make_unique<Worker>());
}

DdsTransport::~DdsTransport() { stop(); }

void DdsTransport::start() {
  if (reading_.exchange(true)) return;
  working_ = true;
  sending_ = true;
  sender_ = std::thread([this] { send_loop(); });
  for (auto& w : workers_) w->thread = std::thread([this, wp = w.get()] { work_loop(*wp); });
  for (const auto& e : endpoints_) {
    readers_.emplace_back([this, r = e->request_reader, p = &e->peer] { read_loop(r, p); });
    readers_.emplace_back([this, r = e->frames_reader, p = &e->peer] { read_loop(r, p); });
  }
}

namespace {
// Robot-session requests (observe, observe_act, act): the interactive class of the transport.
bool is_session_kind(wire::RequestKind k) {
  return k == wire::REQ_OBSERVE || k == wire::REQ_OBSERVE_ACT || k == wire::REQ_ACT;
}
}  // namespace

void DdsTransport::send(const Peer& to, wire::Reply reply) {
  const bool robot = is_session_kind(reply.kind());
  std::optional<Outbound> dropped;
  {
    std::lock_guard<std::mutex> lock(send_mutex_);
    auto& q = send_queue_[robot ? 0 : 1];
    if (q.size() >= max_replies_) {
      dropped = std::move(q.front());
      q.pop_front();
    }
    q.push_back(Outbound{to.identity, std::move(reply)});
  }
  send_cv_.notify_one();
  if (dropped) {
    ++replies_dropped_;
    log_event("error", "reply_dropped",
              {{"client", dropped->reply.client_id()}, {"seq", dropped->reply.seq()}, {"queue_limit", max_replies_}});
  }
}

void DdsTransport::send_loop() {
  for (;;) {
    Outbound out;
    {
      std::unique_lock<std::mutex> lock(send_mutex_);
      send_cv_.wait(lock, [&] { return !send_queue_[0].empty() || !send_queue_[1].empty() || !sending_; });
      auto& q = !send_queue_[0].empty() ? send_queue_[0] : send_queue_[1];
      if (q.empty()) return;  // stopping and everything written
      out = std::move(q.front());
      q.pop_front();
    }
    wire::Reply& r = out.reply;
    const auto it = by_identity_.find(out.identity);
    if (it == by_identity_.end()) {  // a Peer this transport never handed out: a server bug
      ++send_failures_;
      log_event("error", "reply_write_failed", {{"client", r.client_id()}, {"seq", r.seq()}, {"identity", out.identity}});
      continue;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const bool ok = it->second->reply_writer->write(&r);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (!ok) {
      ++send_failures_;
      log_event("error", "reply_write_failed", {{"client", r.client_id()}, {"seq", r.seq()}, {"ms", ms}});
    } else if (ms > 50.0) {
      log_event("warn", "slow_reply_write", {{"client", r.client_id()}, {"seq", r.seq()}, {"ms", ms}});
    }
  }
}

void DdsTransport::stop() {
  reading_ = false;
  for (auto& t : readers_)
    if (t.joinable()) t.join();
  readers_.clear();
  if (working_.exchange(false)) {
    for (auto& w : workers_) w->cv.notify_all();
    for (auto& w : workers_)
      if (w->thread.joinable()) w->thread.join();
  }
  // Last: every reply queued so far (the scheduler has drained before this) is written.
  {
    std::lock_guard<std::mutex> lock(send_mutex_);
    sending_ = false;
  }
  send_cv_.notify_all();
  if (sender_.joinable()) sender_.join();
  // Asynchronous writers send from their own thread: give the last replies up to 2 s to be
  // acknowledged before the participant (and with it the writer) is deleted.
  // (One deadline for all writers: 2 s in total.)
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(2);
  for (const auto& e : endpoints_) {
    const auto left = std::chrono::duration_cast<std::chrono::nanoseconds>(until - std::chrono::steady_clock::now());
    if (left.count() <= 0) break;
    e->reply_writer->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(
        static_cast<int32_t>(left.count() / 1000000000), static_cast<uint32_t>(left.count() % 1000000000)));
  }
}

void DdsTransport::read_loop(fdds::DataReader* reader, const Peer* peer) {
  while (reading_) {
    if (!reader->wait_for_unread_message(eprosima::fastrtps::Duration_t(0, 50000000))) continue;
    for (;;) {
      wire::Request req;
      fdds::SampleInfo info;
      if (reader->take_next_sample(&req, &info) != ReturnCode_t::RETCODE_OK) break;
      if (!info.valid_data) continue;
      ++received_;
      const bool robot = is_session_kind(req.kind());
      const std::string& key = req.kind() == wire::REQ_ACT ? req.act().session_id()
                               : robot                     ? req.observe().session_id()
                                                           : req.id().client_id();
      auto& w = *workers_[std::hash<std::string>{}(key) % workers_.size()];
      bool overloaded = false;
      {
        std::lock_guard<std::mutex> lock(w.mutex);
        if (w.queue[0].size() + w.queue[1].size() >= max_pending_) overloaded = true;
        else w.queue[robot ? 0 : 1].push_back(Inbound{std::move(req), peer});
      }
      if (!overloaded) {
        w.cv.notify_one();
        continue;
      }
      try {  // the overload answer runs on this reader thread: nothing it throws may end it
        handler_(std::move(req), *peer, true);
      } catch (const std::exception& e) {
        log_event("error", "endpoint_failed", {{"error", e.what()}});
      }
    }
  }
}

void DdsTransport::work_loop(Worker& w) {
  for (;;) {
    Inbound in;
    {
      std::unique_lock<std::mutex> lock(w.mutex);
      w.cv.wait(lock, [&] { return !w.queue[0].empty() || !w.queue[1].empty() || !working_; });
      auto& q = !w.queue[0].empty() ? w.queue[0] : w.queue[1];
      if (q.empty()) return;  // stopping and nothing left
      in = std::move(q.front());
      q.pop_front();
    }
    try {
      handler_(std::move(in.request), *in.peer, false);
    } catch (const std::exception& e) {
      log_event("error", "endpoint_failed", {{"error", e.what()}});
    }
  }
}

}  // namespace insightmap::server
