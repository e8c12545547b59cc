// Client library against a real server process: discovery, handshake and version check, typed
// calls, timeouts, retries with the same request id, reconnect + session resume.
#include "support.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

namespace ic = insightmap::clients;
namespace wire = insightmap::wire;
using namespace std::chrono_literals;
using ic::test_support::frame;
using ic::test_support::intrinsics;

namespace {

ic::ClientOptions opts(int domain, const std::string& name) {
  ic::ClientOptions o;
  o.domain = domain;
  o.name = name;
  o.timeout = 5000ms;
  o.discovery_timeout = 20000ms;
  return o;
}

}  // namespace

TEST(Client, NoServerOnTheDomainIsATimeoutNamingTheDomain) {
  auto o = opts(139, "lonely");
  o.discovery_timeout = 600ms;
  ic::Client c(o);
  try {
    c.connect();
    FAIL() << "connected to nothing";
  } catch (const ic::TimeoutError& e) {
    EXPECT_NE(std::string(e.what()).find("domain 139"), std::string::npos) << e.what();
  }
}

TEST(Client, BadOptionsAreRejectedNamingTheField) {
  auto o = opts(300, "x");
  EXPECT_THROW({ ic::Client c(o); }, std::invalid_argument);
  o = opts(130, "x");
  o.qos = "carrier_pigeon";
  EXPECT_THROW({ ic::Client c(o); }, std::invalid_argument);
}

TEST(Client, CallsTimeoutsRetriesResumeAndVersionCheck) {
  auto server = ic::test_support::start_server(130);
  ic::Client c(opts(130, "calls"));
  ic::test_support::wait_ready(c, *server);
  c.wait_ready(std::chrono::seconds(5));
  const auto& info = c.server();
  EXPECT_EQ(info.protocol_version, wire::WIRE_PROTOCOL_VERSION);
  EXPECT_FALSE(info.tasks.empty());
  EXPECT_EQ(info.model.name(), "test-engine") << "wait_ready names the model the server serves";

  // A client of another protocol version gets a clear error naming both versions.
  {
    auto o = opts(130, "old");
    o.protocol_version = 7;
    ic::Client old(o);
    try {
      old.connect();
      FAIL() << "a version-7 client was accepted";
    } catch (const ic::ProtocolError& e) {
      const std::string w = e.what();
      EXPECT_NE(w.find("protocol_version"), std::string::npos) << w;
      EXPECT_NE(w.find("7"), std::string::npos) << w;
    }
  }

  // Retry with the same id after a lost request: the call succeeds on the second attempt.
  {
    ic::CallOptions co;
    co.timeout = 400ms;
    co.retries = 2;
    c.drop_next_writes(1);
    ic::CallStats st;
    const auto r = c.call(ic::make_request(wire::REQ_STATUS), co, &st);
    EXPECT_EQ(r.error(), wire::OK);
    EXPECT_EQ(st.attempts, 2);
    EXPECT_GE(st.round_trip_ms, 400.0);
  }
  // Every attempt lost: TimeoutError after retries + 1 attempts.
  {
    ic::CallOptions co;
    co.timeout = 200ms;
    co.retries = 1;
    c.drop_next_writes(2);
    try {
      c.call(ic::make_request(wire::REQ_STATUS), co);
      FAIL() << "no timeout";
    } catch (const ic::TimeoutError& e) {
      EXPECT_NE(std::string(e.what()).find("2 attempt"), std::string::npos) << e.what();
    }
  }
  // Error replies become ServerError with the server's field.
  try {
    c.act("no-such-session", 0);
    FAIL() << "act on an unknown session succeeded";
  } catch (const ic::ServerError& e) {
    EXPECT_EQ(e.code, wire::NOT_FOUND) << e.what();
  }

  // Session: two frames, reconnect (new participant), resume by id: the memory is still there.
  const auto s = c.open_session("go to the door", intrinsics());
  ASSERT_FALSE(s.session_id().empty());
  c.observe(s.session_id(), frame(0));
  const auto a = c.observe_act(s.session_id(), frame(1));
  EXPECT_EQ(a.session_id(), s.session_id());
  EXPECT_FALSE(a.action_text().empty());
  c.reconnect();
  const auto resumed = c.open_session("go to the door", intrinsics(), {}, s.session_id());
  EXPECT_TRUE(resumed.resumed());
  EXPECT_EQ(resumed.session_id(), s.session_id());
  EXPECT_EQ(resumed.steps(), 2u);
  const auto a2 = c.observe_act(s.session_id(), frame(2));
  EXPECT_EQ(a2.step(), 2u);
  c.close_session(s.session_id());
  // Resuming a closed session is NOT_FOUND naming the field.
  try {
    c.open_session("x", intrinsics(), {}, s.session_id());
    FAIL() << "resumed a closed session";
  } catch (const ic::ServerError& e) {
    EXPECT_EQ(e.code, wire::NOT_FOUND);
    EXPECT_EQ(e.field, "open_session.resume_session_id");
  }
  EXPECT_EQ(server->stop(), 0);
}
