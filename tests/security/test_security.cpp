// Live checks of DDS Security (issue 19, docs/security.md) on loopback: keys from
// scripts/dds-security-keys, insightmapd-testengine with --security-dir, clients with their
// identity folders. Domains 140 (secure server), 141 (the open-domain control of the capture),
// 142 (start-up failures; nothing starts), 143 (a server whose keystore revoked robotB). Each check is named after the list (a)-(g).
#include "../clients/support.hpp"

#include "insightmap/clients/client.hpp"
#include "insightmap/clients/process.hpp"
#include "insightmap/protocol/dds.hpp"
#include "insightmap/protocol/security.hpp"
#include "insightmap/wire/insightmapPubSubTypes.h"

#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/rtps/network/SenderResource.h>
#include <fastdds/rtps/transport/ChainingTransport.h>
#include <fastdds/rtps/transport/ChainingTransportDescriptor.h>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <array>
#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <future>
#include <mutex>
#include <sstream>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>

namespace ic = insightmap::clients;
namespace ip = insightmap::protocol;
namespace wire = insightmap::wire;
namespace fdds = eprosima::fastdds::dds;
namespace frtps = eprosima::fastdds::rtps;
namespace rtps = eprosima::fastrtps::rtps;
namespace fs = std::filesystem;
using namespace std::chrono_literals;
using ic::test_support::frame;
using ic::test_support::intrinsics;
using ic::test_support::run_command;
using ic::test_support::server_args;
using ic::test_support::wait_ready;

namespace {

constexpr int kDomain = 140;
constexpr int kOpenDomain = 141;
constexpr int kFailDomain = 142;
constexpr int kRevokedDomain = 143;
// How long a refused participant is given to receive something it must not (the 5 s).
constexpr auto kDenyWindow = 5s;

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Every byte a participant's UDP transport sends or receives (the wire as a capture on loopback
// would see it), through Fast DDS's ChainingTransport over a 127.0.0.1-only UDPv4 transport.
struct Capture {
  std::mutex m;
  std::string bytes;
  std::size_t datagrams = 0;
  void add(const rtps::octet* data, std::uint32_t size) {
    std::lock_guard<std::mutex> lock(m);
    bytes.append(reinterpret_cast<const char*>(data), size);
    ++datagrams;
  }
  bool contains(const std::string& text) {
    std::lock_guard<std::mutex> lock(m);
    return bytes.find(text) != std::string::npos;
  }
  std::size_t size() {
    std::lock_guard<std::mutex> lock(m);
    return bytes.size();
  }
};

class RecordingTransport;

struct RecordingDescriptor final : frtps::ChainingTransportDescriptor {
  RecordingDescriptor(std::shared_ptr<frtps::TransportDescriptorInterface> low, std::shared_ptr<Capture> c)
      : ChainingTransportDescriptor(std::move(low)), capture(std::move(c)) {}
  frtps::TransportInterface* create_transport() const override;
  std::shared_ptr<Capture> capture;
};

class RecordingTransport final : public frtps::ChainingTransport {
 public:
  explicit RecordingTransport(const RecordingDescriptor& d) : ChainingTransport(d), descriptor_(d) {}
  frtps::TransportDescriptorInterface* get_configuration() override { return &descriptor_; }
  bool send(rtps::SenderResource* low, const rtps::octet* buffer, std::uint32_t size, rtps::LocatorsIterator* begin,
            rtps::LocatorsIterator* end, const std::chrono::steady_clock::time_point& timeout) override {
    descriptor_.capture->add(buffer, size);
    return low->send(buffer, size, begin, end, timeout);
  }
  void receive(frtps::TransportReceiverInterface* next, const rtps::octet* buffer, std::uint32_t size,
               const rtps::Locator_t& local, const rtps::Locator_t& remote) override {
    descriptor_.capture->add(buffer, size);
    next->OnDataReceived(buffer, size, local, remote);
  }

 private:
  RecordingDescriptor descriptor_;
};

frtps::TransportInterface* RecordingDescriptor::create_transport() const { return new RecordingTransport(*this); }

// Only UDP on 127.0.0.1, every datagram recorded (no shared memory: it would bypass the capture).
ip::ParticipantQosHook record_into(std::shared_ptr<Capture> capture) {
  return [capture](fdds::DomainParticipantQos& qos) {
    auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
    udp->interfaceWhiteList.push_back("127.0.0.1");
    qos.transport().user_transports.clear();
    qos.transport().user_transports.push_back(std::make_shared<RecordingDescriptor>(udp, capture));
    qos.transport().use_builtin_transports = false;
  };
}

ic::ClientOptions opts(int domain, const std::string& name, const std::string& security_dir) {
  ic::ClientOptions o;
  o.domain = domain;
  o.name = name;
  o.timeout = 10000ms;
  o.discovery_timeout = 30000ms;
  o.security_dir = security_dir;
  return o;
}

std::string long_instruction() {
  std::string s;
  while (s.size() < 1900) s += "go past the tall shelf ";
  return s.substr(0, 1900);
}

// The keystore, the refused identities and the secure server, shared by every test of the suite.
class Security : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / ("insightmap-security-" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
    keys_ = (root_ / "keys").string();
    const auto made = run_command(std::string(INSIGHTMAP_SOURCE_DIR) + "/scripts/dds-security-keys " + keys_ +
                                  " --robots robotA,robotB --admin ops");
    ASSERT_EQ(made.code, 0) << made.output;
    const auto bad = run_command(std::string(INSIGHTMAP_SOURCE_DIR) + "/tests/security/make_bad_identities.sh " + keys_ +
                                 " " + (root_ / "bad").string());
    ASSERT_EQ(bad.code, 0) << bad.output;
    // 10 ms per token: a navigation act with the 1,900-byte instruction takes ~5 s (time to try
    // cancelling it), a short one ~0.6 s.
    ::setenv("INSIGHTMAP_TEST_ENGINE_US_PER_TOKEN", "10000", 1);
    server_log_ = (root_ / "server.log").string();
    server_ = std::make_unique<ic::ChildProcess>(INSIGHTMAP_CLIENTS_SERVER,
                                                 server_args(kDomain, {"--security-dir", keys_ + "/server"}),
                                                 server_log_);
    ::unsetenv("INSIGHTMAP_TEST_ENGINE_US_PER_TOKEN");
  }
  static void TearDownTestSuite() {
    if (server_) {
      EXPECT_EQ(server_->stop(), 0) << read_text(server_log_);
    }
    server_.reset();
    fs::remove_all(root_);
  }
  static std::string dir(const std::string& name) { return keys_ + "/" + name; }
  static std::string bad(const std::string& name) { return (root_ / "bad" / name).string(); }

  static inline fs::path root_;
  static inline std::string keys_, server_log_;
  static inline std::unique_ptr<ic::ChildProcess> server_;
};

}  // namespace

// The script writes what docs/security.md says, signs and verifies every document, and a second
// run changes no byte.
TEST_F(Security, KeyScriptIsIdempotentAndEveryDocumentVerifies) {
  const std::string sums = "cd " + keys_ + " && find . -type f | sort | xargs sha256sum";
  const auto before = run_command(sums);
  const auto again = run_command(std::string(INSIGHTMAP_SOURCE_DIR) + "/scripts/dds-security-keys " + keys_ +
                                 " --robots robotA,robotB --admin ops");
  ASSERT_EQ(again.code, 0) << again.output;
  EXPECT_EQ(run_command(sums).output, before.output) << "a second run rewrote files";
  for (const char* who : {"server", "robotA", "robotB", "ops"}) {
    for (const char* doc : {"governance.p7s", "permissions.p7s"}) {
      const auto v = run_command("openssl smime -verify -text -in " + dir(who) + "/" + doc + " -CAfile " + keys_ +
                                 "/ca/permissions_ca.cert.pem -out /dev/null");
      EXPECT_EQ(v.code, 0) << who << "/" << doc << ": " << v.output;
    }
    const auto c = run_command("openssl verify -CAfile " + keys_ + "/ca/identity_ca.cert.pem " + dir(who) + "/cert.pem");
    EXPECT_EQ(c.code, 0) << c.output;
    EXPECT_NO_THROW(ip::load_security_identity(dir(who)));
  }
  const std::string perm = read_text(dir("robotA") + "/permissions.xml");
  EXPECT_NE(perm.find("<default>DENY</default>"), std::string::npos);
  EXPECT_NE(perm.find("<topic>insightmap/reply/robotA</topic>"), std::string::npos);
  EXPECT_EQ(perm.find("robotB"), std::string::npos) << "robotA's grant names nothing of robotB";
  const std::string gov = read_text(keys_ + "/governance.xml");
  EXPECT_NE(gov.find("<allow_unauthenticated_participants>false"), std::string::npos);
  EXPECT_NE(gov.find("<rtps_protection_kind>ENCRYPT"), std::string::npos);
  EXPECT_NE(gov.find("<data_protection_kind>ENCRYPT"), std::string::npos);
  EXPECT_NE(run_command(std::string(INSIGHTMAP_SOURCE_DIR) + "/scripts/dds-security-keys " + keys_ +
                        " --robots 'robot*' --admin ops").code, 0)
      << "a name that is a permission pattern is refused";
}

// A missing or invalid file: insightmapd and the client library refuse to start, naming the file.
TEST_F(Security, MissingOrInvalidFilesAreNamed) {
  const fs::path copy = root_ / "broken-server";
  const auto start_with = [&](const std::string& breakage) {
    fs::remove_all(copy);
    fs::copy(dir("server"), copy);
    run_command(breakage);
    const std::string cmd = std::string(INSIGHTMAP_CLIENTS_SERVER) + " --domain " + std::to_string(kFailDomain) +
                            " --metrics-port -1 --security-dir " + copy.string();
    return run_command(cmd);
  };
  auto r = start_with("rm " + (copy / "cert.pem").string());
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find((copy / "cert.pem").string() + ": missing"), std::string::npos) << r.output;
  r = start_with("echo garbage > " + (copy / "governance.p7s").string());
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find((copy / "governance.p7s").string()), std::string::npos) << r.output;
  r = start_with("cp " + bad("foreign") + "/server/permissions.p7s " + copy.string());
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find((copy / "permissions.p7s").string() + ": signature does not verify"), std::string::npos)
      << r.output;
  r = start_with("cp " + dir("robotA") + "/identity.json " + copy.string());
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find("needs the server identity"), std::string::npos) << r.output;

  try {
    ic::Client c(opts(kFailDomain, "expired", bad("expired")));
    FAIL() << "a client started with an expired certificate";
  } catch (const ip::SecurityError& e) {
    EXPECT_NE(std::string(e.what()).find(bad("expired") + "/cert.pem: certificate has expired"), std::string::npos)
        << e.what();
  }
}

// (a) both robots work; (b) B's reader on A's reply topic receives nothing while A is served;
// (d) no certificate, a foreign CA's certificate, an expired one, forged permissions: nothing matches.
TEST_F(Security, RobotsWorkAndNothingElseMatches) {
  ic::Client a(opts(kDomain, "robotA-nav", dir("robotA")));
  ic::Client b(opts(kDomain, "robotB-nav", dir("robotB")));
  wait_ready(a, *server_);
  wait_ready(b, *server_);
  EXPECT_EQ(a.identity(), "robotA");
  EXPECT_EQ(a.status().health(), wire::READY);

  // (b) robotB's own, valid identity may not even create a reader on robotA's replies
  // (access control checks locally), and with forged permissions (locally allowed, signed by a
  // rogue CA) the server refuses to match it.
  {
    auto id_b = ip::load_security_identity(dir("robotB"));
    ip::Participant p(ip::qos_profile_path("localhost"), "insightmap_localhost", kDomain, &id_b);
    fdds::TypeSupport reply_type(new wire::ReplyPubSubType());
    auto* t = p.topic(ip::reply_topic("robotA"), reply_type);
    EXPECT_THROW(p.reader(t, "insightmap_reply_reader"), ip::DdsError);
  }
  ip::load_qos_set(ip::qos_set("localhost"));
  struct Spy {
    std::string what;
    std::unique_ptr<ip::Participant> participant;
    fdds::DataReader* reader = nullptr;
    fdds::DataWriter* writer = nullptr;
  };
  std::vector<Spy> spies;
  const auto spy = [&](const std::string& what, const ip::SecurityIdentity* id, const std::string& reply_topic,
                       const std::string& request_topic) {
    Spy s;
    s.what = what;
    try {
      s.participant = std::make_unique<ip::Participant>(ip::qos_profile_path("localhost"), "insightmap_localhost",
                                                        kDomain, id);
      fdds::TypeSupport reply_type(new wire::ReplyPubSubType());
      fdds::TypeSupport request_type(new wire::RequestPubSubType());
      s.reader = s.participant->reader(s.participant->topic(reply_topic, reply_type), "insightmap_reply_reader");
      s.writer = s.participant->writer(s.participant->topic(request_topic, request_type), "insightmap_request_writer");
    } catch (const ip::DdsError& e) {
      // Refused before it reached the wire (e.g. Fast DDS will not start an expired identity):
      // it matches nothing a fortiori.
      std::cout << "[security] " << what << ": refused locally: " << e.what() << "\n";
      return;
    }
    spies.push_back(std::move(s));
  };
  spy("no certificate, robotA's topics", nullptr, ip::reply_topic("robotA"), ip::request_topic("robotA"));
  spy("no certificate, the open topics", nullptr, ip::reply_topic(""), ip::request_topic(""));
  const auto foreign = ip::load_security_identity(bad("foreign") + "/robotA");
  spy("robotA from a foreign CA", &foreign, ip::reply_topic("robotA"), ip::request_topic("robotA"));
  ip::SecurityIdentity expired = ip::load_security_identity(dir("robotB"));
  expired.certificate = bad("expired") + "/cert.pem";  // past our own check: what Fast DDS does with it
  spy("robotB with an expired certificate", &expired, ip::reply_topic("robotB"), ip::request_topic("robotB"));
  const auto rogue = ip::load_security_identity(bad("rogue"));
  spy("robotB with forged permissions", &rogue, ip::reply_topic("robotA"), ip::request_topic("robotB"));
  ASSERT_GE(spies.size(), 4u) << "the no-certificate, foreign-CA and forged-permissions participants start";

  // (a) while the spies listen, both robots run sessions; A's replies keep flowing.
  const auto drive = [](ic::Client& c, const std::string& instruction, int steps) {
    const auto s = c.open_session(instruction, intrinsics());
    int ok = 0;
    for (int i = 0; i < steps; ++i) ok += !c.observe_act(s.session_id(), frame(static_cast<std::uint32_t>(i))).action_text().empty();
    c.close_session(s.session_id());
    return ok;
  };
  const auto t0 = std::chrono::steady_clock::now();
  auto b_done = std::async(std::launch::async, [&] { return drive(b, "go to the kitchen", 3); });
  int a_ok = 0, a_steps = 0;
  while (std::chrono::steady_clock::now() - t0 < kDenyWindow) {
    a_ok += drive(a, "go to the bedroom", 2);
    a_steps += 2;
  }
  EXPECT_EQ(b_done.get(), 3);
  EXPECT_EQ(a_ok, a_steps);
  EXPECT_GE(a_steps, 2);
  EXPECT_EQ(a.duplicate_replies(), 0u);
  EXPECT_EQ(b.duplicate_replies(), 0u);

  for (auto& s : spies) {
    fdds::SubscriptionMatchedStatus sub;
    s.reader->get_subscription_matched_status(sub);
    fdds::PublicationMatchedStatus pub;
    s.writer->get_publication_matched_status(pub);
    EXPECT_EQ(sub.total_count, 0) << s.what << ": its reader matched a writer";
    EXPECT_EQ(pub.total_count, 0) << s.what << ": its writer matched a reader";
    wire::Reply r;
    fdds::SampleInfo info;
    EXPECT_NE(s.reader->take_next_sample(&r, &info), eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK)
        << s.what << " received a reply";
  }
}

// (c) B's observe, act, imagine, close, resume or cancel on A's session gets NOT_FOUND, and A's
// session is unchanged; (e) B claiming A's client_id gains nothing; A's own identity can cancel.
TEST_F(Security, AnotherIdentityCannotTouchASessionOrCancel) {
  ic::Client a(opts(kDomain, "robotA-own", dir("robotA")));
  wait_ready(a, *server_);
  auto o = opts(kDomain, "robotB-thief", dir("robotB"));
  o.client_id = a.id();  // (e): B claims A's client id
  ic::Client b(o);
  wait_ready(b, *server_);

  const auto s = a.open_session("go to the bedroom", intrinsics());
  a.observe_act(s.session_id(), frame(0));
  a.observe(s.session_id(), frame(1));
  const auto steps_before = a.open_session("", intrinsics(), {}, s.session_id()).steps();
  ASSERT_EQ(steps_before, 2u);

  ic::CallOptions soft;
  soft.throw_on_error = false;
  const auto expect_not_found = [&](wire::Request r, bool frames, const std::string& what) {
    ic::CallOptions co = soft;
    co.frames_topic = frames;
    const auto reply = b.call(std::move(r), co);
    EXPECT_EQ(reply.error(), wire::NOT_FOUND) << what << ": " << ic::describe_error(reply);
  };
  {
    auto r = ic::make_request(wire::REQ_OBSERVE);
    r.observe().session_id(s.session_id());
    r.observe().frame(frame(2));
    expect_not_found(r, true, "observe");
    r.kind(wire::REQ_OBSERVE_ACT);
    expect_not_found(r, true, "observe_act");
  }
  {
    auto r = ic::make_request(wire::REQ_ACT);
    r.act().session_id(s.session_id());
    r.act().step(1);
    expect_not_found(r, false, "act");
  }
  {
    auto r = ic::make_request(wire::REQ_IMAGINE);
    r.imagine().session_id(s.session_id());
    expect_not_found(r, false, "imagine");
  }
  {
    auto r = ic::make_request(wire::REQ_OPEN_SESSION);
    r.open_session().resume_session_id(s.session_id());
    r.open_session().intrinsics(intrinsics());
    expect_not_found(r, false, "resume");
  }
  {
    auto r = ic::make_request(wire::REQ_CLOSE_SESSION);
    r.close_session().session_id(s.session_id());
    expect_not_found(r, false, "close");
  }
  const auto after = a.open_session("", intrinsics(), {}, s.session_id());
  EXPECT_EQ(after.steps(), steps_before) << "B's calls changed A's session";
  EXPECT_NO_THROW(a.act(s.session_id(), 1)) << "A's session still works";
  EXPECT_EQ(a.duplicate_replies(), 0u) << "A received replies to B's requests";

  // Cancel: A's long act is running; B (with A's client_id) cancels every seq A may have used and
  // gets NOT_FOUND each time; then robotA's own identity cancels it.
  const auto slow = a.open_session(long_instruction(), intrinsics());
  a.observe(slow.session_id(), frame(0));
  auto act = std::async(std::launch::async, [&]() -> wire::ErrorCode {
    try {
      a.act(slow.session_id(), 0);
      return wire::OK;
    } catch (const ic::ServerError& e) {
      return e.code;
    }
  });
  std::this_thread::sleep_for(300ms);
  constexpr std::uint64_t kSeqs = 48;  // far more than A has sent
  for (std::uint64_t seq = 1; seq <= kSeqs; ++seq) {
    auto r = ic::make_request(wire::REQ_CANCEL);
    r.cancel().seq(seq);
    const auto reply = b.call(r, soft);
    EXPECT_EQ(reply.error(), wire::NOT_FOUND) << "B cancelled A's seq " << seq;
  }
  ASSERT_EQ(act.wait_for(0s), std::future_status::timeout) << "A's act finished before the cancel attempts were over";
  {
    // robotA's identity, A's client_id, seqs far above A's own: replies go to A's topic and are
    // dropped there as unknown seqs (counted as duplicates).
    auto id_a = ip::load_security_identity(dir("robotA"));
    ip::Participant p(ip::qos_profile_path("localhost"), "insightmap_localhost", kDomain, &id_a);
    fdds::TypeSupport request_type(new wire::RequestPubSubType());
    auto* w = p.writer(p.topic(ip::request_topic("robotA"), request_type), "insightmap_request_writer");
    ASSERT_TRUE(ip::wait_for_readers(w, 1, 20s));
    for (std::uint64_t seq = 1; seq <= kSeqs; ++seq) {
      auto r = ic::make_request(wire::REQ_CANCEL);
      r.id().client_id(a.id());
      r.id().seq(1000000 + seq);
      r.cancel().seq(seq);
      ASSERT_TRUE(w->write(&r));
    }
    EXPECT_EQ(act.get(), wire::CANCELLED) << "robotA's own cancel did not reach its request";
    w->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(5, 0));
  }
  a.close_session(slow.session_id());
  a.close_session(s.session_id());
}

// (f) RELOAD and UPLOAD_SCENE need the admin identity.
TEST_F(Security, OnlyTheAdminReloadsOrUploads) {
  ic::Client robot(opts(kDomain, "robotB-reload", dir("robotB")));
  ic::Client admin(opts(kDomain, "ops", dir("ops")));
  wait_ready(robot, *server_);
  wait_ready(admin, *server_);
  ic::CallOptions soft;
  soft.throw_on_error = false;
  auto reload = ic::make_request(wire::REQ_RELOAD);
  reload.reload().checkpoint_dir("models/checkpoint-two");
  auto r = robot.call(reload, soft);
  EXPECT_EQ(r.error(), wire::INVALID_ARGUMENT) << ic::describe_error(r);
  EXPECT_EQ(r.error_field(), "kind");
  EXPECT_NE(r.error_message().find("admin"), std::string::npos) << r.error_message();
  auto upload = ic::make_request(wire::REQ_UPLOAD_SCENE);
  upload.upload_scene().scene_name("procedural:1");
  r = robot.call(upload, soft);
  EXPECT_EQ(r.error(), wire::INVALID_ARGUMENT) << ic::describe_error(r);
  EXPECT_EQ(r.error_field(), "kind");
  r = admin.call(reload, soft);
  EXPECT_EQ(r.error(), wire::OK) << ic::describe_error(r);
  EXPECT_EQ(r.status().model().checkpoint(), "models/checkpoint-two");
}

// (g) The bytes on the wire hold no instruction text with security on; the same capture of an open
// domain does (so the capture sees what it should).
TEST_F(Security, WireHoldsNoPlaintextInstruction) {
  const std::string instruction = "fetch the violet umbrella from the hallway closet";
  const auto run = [&](int domain, const std::string& security_dir, ic::ChildProcess& server) {
    auto capture = std::make_shared<Capture>();
    auto o = opts(domain, "capture", security_dir);
    o.participant_qos_hook = record_into(capture);
    ic::Client c(o);
    wait_ready(c, server);
    const auto s = c.open_session(instruction, intrinsics());
    c.observe_act(s.session_id(), frame(0));
    c.close_session(s.session_id());
    return capture;
  };
  const auto secure = run(kDomain, dir("robotA"), *server_);
  EXPECT_GT(secure->size(), 10000u) << "the capture saw the traffic";
  EXPECT_FALSE(secure->contains(instruction)) << "plaintext instruction on the wire with security on";
  EXPECT_FALSE(secure->contains("go to the")) << "instruction text of other sessions";

  const std::string log = (root_ / "open-server.log").string();
  ic::ChildProcess open_server(INSIGHTMAP_CLIENTS_SERVER, server_args(kOpenDomain), log);
  const auto open = run(kOpenDomain, "", open_server);
  EXPECT_TRUE(open->contains(instruction)) << "the control capture of the open domain misses the instruction";
  EXPECT_EQ(open_server.stop(), 0);
  EXPECT_NE(read_text(log).find("\"domain_open\""), std::string::npos) << "no start-up warning that the domain is open";
  std::cout << "[security] captured " << secure->size() << " bytes encrypted, " << open->size() << " bytes open\n";
}

// Revocation: after `--revoke robotB` every folder carries the identity CA's CRL; a server started
// with it refuses robotB's (unchanged, still unexpired) certificate while robotA works, and
// robotB's own folder from the new keystore says it is revoked.
TEST_F(Security, RevokedCertificateMatchesNothing) {
  const std::string revoked_keys = (root_ / "revoked-keys").string();
  fs::copy(keys_, revoked_keys, fs::copy_options::recursive);
  const auto made = run_command(std::string(INSIGHTMAP_SOURCE_DIR) + "/scripts/dds-security-keys " + revoked_keys +
                                " --robots robotA,robotB --admin ops --revoke robotB");
  ASSERT_EQ(made.code, 0) << made.output;
  ASSERT_TRUE(fs::exists(revoked_keys + "/server/identity_crl.pem"));
  try {
    ip::load_security_identity(revoked_keys + "/robotB");
    FAIL() << "a revoked identity loads";
  } catch (const ip::SecurityError& e) {
    EXPECT_NE(std::string(e.what()).find("cert.pem: is revoked"), std::string::npos) << e.what();
  }
  const std::string log = (root_ / "revoked-server.log").string();
  ic::ChildProcess server(INSIGHTMAP_CLIENTS_SERVER, server_args(kRevokedDomain, {"--security-dir", revoked_keys + "/server"}),
                          log);
  ic::Client a(opts(kRevokedDomain, "robotA-crl", revoked_keys + "/robotA"));
  wait_ready(a, server);
  // robotB's folder from before the revocation: no CRL of its own, the same certificate.
  auto o = opts(kRevokedDomain, "robotB-revoked", dir("robotB"));
  o.discovery_timeout = std::chrono::duration_cast<std::chrono::milliseconds>(kDenyWindow);
  ic::Client b(o);
  EXPECT_THROW(b.connect(), ic::TimeoutError) << "a revoked certificate matched the server";
  EXPECT_EQ(a.status().health(), wire::READY) << "robotA is still served";
  EXPECT_EQ(server.stop(), 0) << read_text(log);
}
