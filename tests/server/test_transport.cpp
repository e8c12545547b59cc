// The transport's reply queue is bounded (issue 18): with the sender not yet running, replies past
// max_replies drop the oldest of their class and are counted; the rest are written once it runs.
// Real Fast DDS participant on the localhost profile, domain 136.
#include "insightmap/server/transport.hpp"

#include "insightmap/protocol/wire.hpp"

#include <gtest/gtest.h>

using namespace insightmap;

TEST(Transport, ReplyQueueIsBoundedPerClassAndCountsDrops) {
  server::DdsTransport t(protocol::qos_set("localhost"), 136, [](wire::Request&&, const server::Peer&, bool) {}, 1, 16, 8);
  const auto send = [&](wire::RequestKind kind, const std::string& client, std::uint32_t count) {
    for (std::uint32_t i = 0; i < count; ++i) {
      wire::Reply r;
      r.kind(kind);
      r.client_id(client);
      r.seq(i);
      t.send(server::Peer{}, r);
    }
  };
  send(wire::REQ_QA, "batch", 10);
  EXPECT_EQ(t.replies_dropped(), 2u);
  send(wire::REQ_OBSERVE_ACT, "robot", 8);  // robot replies have their own bound
  EXPECT_EQ(t.replies_dropped(), 2u);
  t.start();
  t.stop();  // writes what is queued (no reader matched: nothing waits for acknowledgements)
  EXPECT_EQ(t.send_failures(), 0u);
}

// The reply topic was keyed by client_id, and a DDS writer keeps every instance it ever wrote until
// it is unregistered (Fast DDS never reuses an empty one): with max_instances 64, the 65th client id
// of a server's life got no reply at all (found by the soak, issue 18). Reply has no key now, so any
// number of client ids over a server's life is answered.
TEST(Transport, ManyClientIdsOverTimeAreAllAnswered) {
  server::DdsTransport t(protocol::qos_set("localhost"), 136, [](wire::Request&&, const server::Peer&, bool) {}, 1, 16,
                         1024);
  t.start();
  for (int c = 0; c < 400; ++c) {
    wire::Reply r;
    r.kind(wire::REQ_STATUS);
    r.client_id("client-" + std::to_string(c));
    r.seq(1);
    t.send(server::Peer{}, r);
  }
  t.stop();
  EXPECT_EQ(t.send_failures(), 0u);
  EXPECT_EQ(t.replies_dropped(), 0u);
}
