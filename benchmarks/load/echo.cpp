#include "echo.hpp"

#include "insightmap/protocol/dds.hpp"
#include "insightmap/protocol/reply_filter.hpp"
#include "insightmap/protocol/security.hpp"
#include "insightmap/protocol/wire.hpp"
#include "insightmap/wire/insightmapPubSubTypes.h"

#include <fastdds/dds/subscriber/SampleInfo.hpp>

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <stdexcept>
#include <thread>

namespace insightmap::bench {

namespace fdds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;
using Clock = std::chrono::steady_clock;

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

eprosima::fastrtps::Duration_t duration(int ms) {
  return eprosima::fastrtps::Duration_t(ms / 1000, static_cast<std::uint32_t>(ms % 1000) * 1000000u);
}

}  // namespace

// One type object each (its constructor computes the type's maximum size and allocates a key
// buffer); the size providers only read the sample, so robot threads may share them.
std::size_t serialized_bytes(const wire::Request& r) {
  static wire::RequestPubSubType t;
  return t.getSerializedSizeProvider(const_cast<wire::Request*>(&r))();
}

std::size_t serialized_bytes(const wire::Reply& r) {
  static wire::ReplyPubSubType t;
  return t.getSerializedSizeProvider(const_cast<wire::Reply*>(&r))();
}

int run_echo_server(const std::string& qos_name, int domain, std::size_t reply_bytes, double max_seconds) {
  std::signal(SIGTERM, on_signal);
  std::signal(SIGINT, on_signal);
  protocol::register_wire_type_objects();
  const auto qos = protocol::qos_set(qos_name);
  protocol::load_qos_set(qos);
  protocol::Participant p(qos.xml_path, qos.participant, domain);
  protocol::register_reply_filter(p.get());
  auto* in = p.reader(p.topic(protocol::frames_topic(""), fdds::TypeSupport(new wire::RequestPubSubType())),
                      qos.frames_reader);
  auto* out = p.writer(p.topic(protocol::reply_topic(""), fdds::TypeSupport(new wire::ReplyPubSubType())),
                       qos.reply_writer);
  const auto t0 = Clock::now();
  wire::Request req;
  fdds::SampleInfo info;
  while (!g_stop.load() && std::chrono::duration<double>(Clock::now() - t0).count() < max_seconds) {
    if (!in->wait_for_unread_message(duration(100))) continue;
    while (in->take_next_sample(&req, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      wire::Reply rep;
      rep.protocol_version(wire::WIRE_PROTOCOL_VERSION);
      rep.client_id(req.id().client_id());
      rep.seq(req.id().seq());
      rep.kind(req.kind());
      const std::size_t base = serialized_bytes(rep);
      if (reply_bytes > base) rep.error_message(std::string(reply_bytes - base, 'x'));
      if (!out->write(&rep)) return 1;
    }
  }
  return 0;
}

struct EchoRequester::Impl {
  std::unique_ptr<protocol::Participant> participant;
  fdds::DataWriter* writer = nullptr;
  fdds::DataReader* reader = nullptr;
  std::string client_id;
  std::uint64_t seq = 0;
  int domain = 0;
};

EchoRequester::EchoRequester(const std::string& qos_name, int domain) : impl_(std::make_unique<Impl>()) {
  protocol::register_wire_type_objects();
  const auto qos = protocol::qos_set(qos_name);
  protocol::load_qos_set(qos);
  impl_->domain = domain;
  impl_->client_id = "bench-echo-" + std::to_string(::getpid());
  impl_->participant = std::make_unique<protocol::Participant>(qos.xml_path, qos.participant, domain);
  auto& p = *impl_->participant;
  impl_->writer = p.writer(p.topic(protocol::frames_topic(""), fdds::TypeSupport(new wire::RequestPubSubType())),
                           qos.frames_writer);
  auto* reply_topic = p.topic(protocol::reply_topic(""), fdds::TypeSupport(new wire::ReplyPubSubType()));
  auto* filtered = protocol::create_reply_filter_topic(p.get(), reply_topic, impl_->client_id);
  impl_->reader = p.subscriber()->create_datareader_with_profile(filtered, qos.reply_reader);
  if (!impl_->reader) throw protocol::DdsError("echo: cannot create the reply reader");
}

EchoRequester::~EchoRequester() = default;

void EchoRequester::connect(int timeout_ms) {
  const auto deadline = Clock::now() + std::chrono::milliseconds(timeout_ms);
  if (!protocol::wait_for_readers(impl_->writer, 1, std::chrono::milliseconds(timeout_ms)))
    throw std::runtime_error("echo: no echo server on DDS domain " + std::to_string(impl_->domain));
  // The echo's reply writer matches our reader a little later: retry one small request until then.
  wire::Request probe;
  probe.kind(wire::REQ_STATUS);
  while (Clock::now() < deadline) {
    try {
      round_trip_ms(probe, 200);
      return;
    } catch (const std::runtime_error&) {
    }
  }
  throw std::runtime_error("echo: no reply from the echo server on DDS domain " + std::to_string(impl_->domain) +
                           " within " + std::to_string(timeout_ms) + " ms");
}

double EchoRequester::round_trip_ms(wire::Request request, int timeout_ms) {
  const std::uint64_t seq = ++impl_->seq;
  request.protocol_version(wire::WIRE_PROTOCOL_VERSION);
  request.id().client_id(impl_->client_id);
  request.id().seq(seq);
  const auto t0 = Clock::now();
  const auto deadline = t0 + std::chrono::milliseconds(timeout_ms);
  if (!impl_->writer->write(&request)) throw std::runtime_error("echo: DDS write failed");
  wire::Reply rep;
  fdds::SampleInfo info;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
    if (left <= 0) throw std::runtime_error("echo: no reply to seq " + std::to_string(seq));
    if (!impl_->reader->wait_for_unread_message(duration(static_cast<int>(left)))) continue;
    while (impl_->reader->take_next_sample(&rep, &info) == ReturnCode_t::RETCODE_OK)
      if (info.valid_data && rep.seq() == seq)
        return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  }
}

}  // namespace insightmap::bench
