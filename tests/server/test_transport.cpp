// The transport's reply queue is bounded (issue 18): with the sender not yet running, replies past
// max_replies drop the oldest of their class and are counted; the rest are written once it runs.
// Real Fast DDS participant on the localhost profile, domain 136.
#include "insightmap/server/transport.hpp"

#include "insightmap/protocol/wire.hpp"

#include <gtest/gtest.h>

using namespace insightmap;

TEST(Transport, ReplyQueueIsBoundedPerClassAndCountsDrops) {
  server::DdsTransport t(protocol::qos_set("localhost"), 136, [](wire::Request&&, bool) {}, 1, 16, 8);
  for (std::uint32_t i = 0; i < 10; ++i) {
    wire::Reply r;
    r.kind(wire::REQ_QA);
    r.client_id("batch");
    r.seq(i);
    t.send(r);
  }
  EXPECT_EQ(t.replies_dropped(), 2u);
  for (std::uint32_t i = 0; i < 8; ++i) {  // robot replies have their own bound
    wire::Reply r;
    r.kind(wire::REQ_OBSERVE_ACT);
    r.client_id("robot");
    r.seq(i);
    t.send(r);
  }
  EXPECT_EQ(t.replies_dropped(), 2u);
  t.start();
  t.stop();  // writes what is queued (no reader matched: nothing waits for acknowledgements)
  EXPECT_EQ(t.send_failures(), 0u);
}
