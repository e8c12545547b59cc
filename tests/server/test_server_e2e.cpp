// End-to-end: the real server binary in bounded mode over loopback DDS (localhost profile), driven
// by the minimal test client. Each test owns a DDS domain (tests/server/CMakeLists.txt lists them).
#include "test_client.hpp"

#include "insightmap/clients/local_http.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>


#include <algorithm>
#include <atomic>
#include <cmath>
#include <fstream>
#include <iterator>
#include <limits>
#include <regex>
#include <thread>

using namespace insightmap;
using namespace insightmap::server::test_support;
using namespace std::chrono_literals;

namespace {

std::vector<std::string> server_args(int domain, std::vector<std::string> extra = {}, int metrics_port = -1) {
  std::vector<std::string> a{"--domain", std::to_string(domain), "--qos", "localhost", "--metrics-port",
                             std::to_string(metrics_port),
                             "--exit-after-idle", "120", "--log-level", "warn"};
  a.insert(a.end(), extra.begin(), extra.end());
  return a;
}

std::string open_session(TestClient& c, const std::string& instruction = "walk to the sofa and stop") {
  auto req = make_request(wire::REQ_OPEN_SESSION);
  req.open_session().instruction(instruction);
  req.open_session().intrinsics(test_intrinsics());
  req.open_session().options().return_map(true);
  auto r = c.call(req);
  EXPECT_EQ(r.error(), wire::OK) << r.error_message();
  return r.session().session_id();
}

wire::Request observe_act(const std::string& session, std::uint32_t step) {
  auto req = make_request(wire::REQ_OBSERVE_ACT);
  req.priority(wire::PRIO_INTERACTIVE);
  req.observe().session_id(session);
  req.observe().frame(test_frame(step, Eigen::Vector3f(0.25f * static_cast<float>(step), 0.0f, 1.2f)));
  return req;
}

std::string upload_scene(TestClient& c, int views = 8) {
  auto req = make_request(wire::REQ_UPLOAD_SCENE);
  for (int i = 0; i < views; ++i)
    req.upload_scene().views().push_back(
        test_scene_view(Eigen::Vector3f(0.5f * static_cast<float>(i % 4), 0.5f * static_cast<float>(i / 4), 1.2f),
                        static_cast<float>(i) * 0.785f));
  auto r = c.call(req);
  EXPECT_EQ(r.error(), wire::OK) << r.error_field() << ": " << r.error_message();
  EXPECT_GT(r.scene().views_selected(), 0u);
  return r.scene().scene_id();
}

wire::Request qa(const std::string& scene, const std::string& question) {
  auto req = make_request(wire::REQ_QA);
  req.qa().scene_id(scene);
  req.qa().question(question);
  return req;
}

}  // namespace

TEST(ServerE2E, NavigationEpisodeWithResumeAndCleanShutdown) {
  const int domain = 110;
  const int port = clients::free_local_port();
  ServerProcess server(server_binary(), server_args(domain, {}, port));
  TestClient c(domain, "robot-nav");
  wait_ready(c, 60s, &server);

  auto hs = c.call(make_request(wire::REQ_HANDSHAKE));
  ASSERT_EQ(hs.error(), wire::OK);
  EXPECT_EQ(hs.handshake().server_protocol_version(), wire::WIRE_PROTOCOL_VERSION);
  EXPECT_EQ(hs.handshake().tasks().size(), 5u);
  EXPECT_GT(hs.handshake().limits().max_queue(), 0u);

  const auto session = open_session(c);
  ASSERT_FALSE(session.empty());
  const int steps = 12;
  int forward = 0, turns = 0;
  for (int t = 0; t < steps; ++t) {
    auto r = c.call(observe_act(session, static_cast<std::uint32_t>(t)), 30s, /*frames=*/true);
    ASSERT_EQ(r.error(), wire::OK) << "step " << t << ": " << r.error_field() << " " << r.error_message();
    EXPECT_EQ(r.kind(), wire::REQ_OBSERVE_ACT);
    EXPECT_EQ(r.act().session_id(), session);
    EXPECT_EQ(r.act().step(), static_cast<std::uint32_t>(t));
    EXPECT_FALSE(r.act().action_text().empty());
    EXPECT_NE(r.act().action(), wire::ACT_UNPARSED) << r.act().action_text();
    forward += r.act().action() == wire::ACT_FORWARD;
    turns += r.act().action() == wire::ACT_TURN_LEFT || r.act().action() == wire::ACT_TURN_RIGHT;
    EXPECT_GT(r.timings().prefill_tokens(), 0u);
    EXPECT_GT(r.timings().decode_tokens(), 0u);
    EXPECT_GT(r.timings().memory_ms(), 0.0f);
    EXPECT_GE(r.timings().total_ms(), r.timings().prefill_ms());
    EXPECT_FALSE(r.act().map_image().data().empty()) << "return_map was requested";
  }
  EXPECT_EQ(forward + turns, steps);

  // A separate observe, then act; then resume the session from a "reconnected" client.
  auto ob = make_request(wire::REQ_OBSERVE);
  ob.observe().session_id(session);
  ob.observe().frame(test_frame(steps, Eigen::Vector3f(3.0f, 0.0f, 1.2f)));
  auto obr = c.call(ob, 30s, true);
  ASSERT_EQ(obr.error(), wire::OK) << obr.error_message();
  EXPECT_EQ(obr.observe().history_views(), 10u);  // session.max_history_views
  {
    TestClient again(domain, "robot-nav-reconnected");
    again.wait_for_server(10s);
    auto req = make_request(wire::REQ_OPEN_SESSION);
    req.open_session().resume_session_id(session);
    auto r = again.call(req);
    ASSERT_EQ(r.error(), wire::OK) << r.error_message();
    EXPECT_TRUE(r.session().resumed());
    EXPECT_EQ(r.session().steps(), static_cast<std::uint32_t>(steps + 1));
    auto act = make_request(wire::REQ_ACT);
    act.act().session_id(session);
    auto ar = again.call(act);
    ASSERT_EQ(ar.error(), wire::OK) << ar.error_message();
    EXPECT_EQ(ar.act().step(), static_cast<std::uint32_t>(steps));
    auto im = make_request(wire::REQ_IMAGINE);
    im.imagine().session_id(session);
    auto imr = again.call(im);
    ASSERT_EQ(imr.error(), wire::OK) << imr.error_message();
    EXPECT_FALSE(imr.imagine().map_image().data().empty());
  }
  // Session ids (issue 18): boot id + 128 random bits; an id of an earlier boot is told apart.
  EXPECT_TRUE(std::regex_match(session, std::regex("nav-[0-9a-f]{8}-[0-9a-f]{32}"))) << session;
  {
    std::string before_restart = session;
    before_restart[4] = before_restart[4] == '0' ? '1' : '0';
    auto req = make_request(wire::REQ_OPEN_SESSION);
    req.open_session().resume_session_id(before_restart);
    auto r = c.call(req);
    EXPECT_EQ(r.error(), wire::NOT_FOUND);
    EXPECT_EQ(r.error_field(), "open_session.resume_session_id");
    EXPECT_NE(r.error_message().find("server restarted; open a new session"), std::string::npos) << r.error_message();
    std::string closed = session;
    closed.back() = closed.back() == '0' ? '1' : '0';
    req.open_session().resume_session_id(closed);
    EXPECT_NE(c.call(req).error_message().find("closed or expired"), std::string::npos);
  }
  auto st = c.call(make_request(wire::REQ_STATUS));
  EXPECT_EQ(st.status().health(), wire::READY);
  EXPECT_EQ(st.status().sessions(), 1u);
  EXPECT_EQ(status_counter(st, "insightmap_requests_total{task=\"nav\",outcome=\"ok\"}"), steps + 1);
  EXPECT_GT(status_counter(st, "insightmap_batch_size_count"), 0);
  const auto metrics = clients::http_get_local(port, "/metrics");
  EXPECT_NE(metrics.find("200 OK"), std::string::npos);
  EXPECT_NE(metrics.find("insightmap_requests_total{task=\"nav\",outcome=\"ok\"} 13"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find("insightmap_stage_seconds_bucket{stage=\"memory\""), std::string::npos);
  EXPECT_NE(metrics.find("insightmap_batch_size_count"), std::string::npos);
  // CPU accounting: the spatial stage of 13 observes did TSDF work, and no stage's CPU exceeds the
  // process's.
  const auto m = clients::parse_prometheus(metrics);
  ASSERT_TRUE(m.count("process_cpu_seconds_total")) << metrics;
  ASSERT_TRUE(m.count("insightmap_stage_cpu_seconds_total{stage=\"spatial\"}")) << metrics;
  ASSERT_TRUE(m.count("insightmap_stage_cpu_seconds_total{stage=\"model\"}")) << metrics;
  EXPECT_GT(m.at("insightmap_stage_cpu_seconds_total{stage=\"spatial\"}"), 0.0);
  EXPECT_LE(m.at("insightmap_stage_cpu_seconds_total{stage=\"spatial\"}") +
                m.at("insightmap_stage_cpu_seconds_total{stage=\"model\"}"),
            m.at("process_cpu_seconds_total"));
  EXPECT_NE(clients::http_get_local(port, "/healthz").find("READY"), std::string::npos);

  // Reload another checkpoint: the model changes, the session survives.
  // Only inside the reload directory (issue 18; here the start-up checkpoint's parent, "models").
  auto outside = make_request(wire::REQ_RELOAD);
  for (const char* dir : {"/etc", "models/../..", "checkpoint-two"}) {
    outside.reload().checkpoint_dir(dir);
    auto orr = c.call(outside);
    EXPECT_EQ(orr.error(), wire::INVALID_ARGUMENT) << dir << ": " << orr.error_message();
    EXPECT_EQ(orr.error_field(), "reload.checkpoint_dir") << dir;
  }
  auto reload = make_request(wire::REQ_RELOAD);
  reload.reload().checkpoint_dir("models/checkpoint-two");
  auto rr = c.call(reload);
  ASSERT_EQ(rr.error(), wire::OK) << rr.error_message();
  EXPECT_EQ(rr.status().model().checkpoint(), "models/checkpoint-two");
  EXPECT_EQ(rr.status().sessions(), 1u);
  auto after = c.call(observe_act(session, steps + 1), 30s, true);
  EXPECT_EQ(after.error(), wire::OK) << after.error_message();

  auto close = make_request(wire::REQ_CLOSE_SESSION);
  close.close_session().session_id(session);
  EXPECT_EQ(c.call(close).error(), wire::OK);
  auto act = make_request(wire::REQ_ACT);
  act.act().session_id(session);
  auto gone = c.call(act);
  EXPECT_EQ(gone.error(), wire::NOT_FOUND);
  EXPECT_EQ(gone.error_field(), "act.session_id");
  EXPECT_EQ(c.foreign_replies(), 0u);
  EXPECT_EQ(server.stop(SIGTERM), 0);
}

TEST(ServerE2E, QaAndGroundingOnAnUploadedScene) {
  const int domain = 111;
  ServerProcess server(server_binary(), server_args(domain));
  TestClient c(domain, "qa-client");
  wait_ready(c, 60s, &server);
  const auto scene = upload_scene(c, 10);
  auto r = c.call(qa(scene, "what colour is the sofa?"));
  ASSERT_EQ(r.error(), wire::OK) << r.error_message();
  EXPECT_FALSE(r.qa().answer().empty());
  auto sq = qa(scene, "what is on my left?");
  sq.qa().situation("I am standing by the sink, facing the door.");
  auto sr = c.call(sq);
  ASSERT_EQ(sr.error(), wire::OK) << sr.error_message();
  EXPECT_GT(sr.timings().cached_prefix_tokens(), 0u) << "second question on the scene reuses its prefix";

  auto g = make_request(wire::REQ_GROUND);
  g.ground().scene_id(scene);
  g.ground().description("the red chair next to the table");
  g.ground().return_map(true);
  auto gr = c.call(g);
  ASSERT_EQ(gr.error(), wire::OK) << gr.error_message();
  EXPECT_FALSE(gr.ground().refined());
  EXPECT_LT(gr.ground().frame_index(), 10u);
  for (int a = 0; a < 3; ++a) {
    EXPECT_TRUE(std::isfinite(gr.ground().box_world().center()[a]));
    EXPECT_GT(gr.ground().box_camera().size()[a], 0.0f);
  }
  EXPECT_FALSE(gr.ground().map_image().data().empty());

  // With proposals: the refined box is one of them.
  wire::Box3 far, near;
  far.center({50.0f, 50.0f, 0.5f});
  far.size({0.5f, 0.5f, 0.5f});
  near.center({gr.ground().box_world().center()[0] + 0.1f, gr.ground().box_world().center()[1],
               gr.ground().box_world().center()[2]});
  near.size({0.4f, 0.5f, 0.6f});
  g.ground().proposals_world({far, near});
  g.ground().return_map(false);
  auto pr = c.call(g);
  ASSERT_EQ(pr.error(), wire::OK) << pr.error_message();
  EXPECT_TRUE(pr.ground().refined());
  EXPECT_LT(pr.ground().proposal_index(), 2u);
  EXPECT_TRUE(pr.ground().map_image().data().empty());
  const auto& chosen = pr.ground().proposal_index() == 0 ? far : near;
  EXPECT_EQ(pr.ground().refined_box_world().center(), chosen.center());

  // A bad proposal is named.
  wire::Box3 bad;
  bad.size({0.0f, 1.0f, 1.0f});
  g.ground().proposals_world({near, bad});
  auto br = c.call(g);
  EXPECT_EQ(br.error(), wire::INVALID_ARGUMENT);
  EXPECT_EQ(br.error_field(), "ground.proposals_world[1].size");
  // A scene the server builds itself: a generated apartment, coverage-selected views.
  auto named = make_request(wire::REQ_UPLOAD_SCENE);
  named.upload_scene().scene_name("procedural:7");
  auto nr = c.call(named, 120s);
  ASSERT_EQ(nr.error(), wire::OK) << nr.error_message();
  EXPECT_GE(nr.scene().views_selected(), 4u);
  EXPECT_LE(nr.scene().views_selected(), 24u);
  EXPECT_EQ(c.call(qa(nr.scene().scene_id(), "how many rooms are there?")).error(), wire::OK);
  named.upload_scene().scene_name("procedural:seven");
  auto bn = c.call(named);
  EXPECT_EQ(bn.error(), wire::INVALID_ARGUMENT);
  EXPECT_EQ(bn.error_field(), "upload_scene.scene_name");
  // Text that is not UTF-8 is the client's error, named (issue 18: it was INTERNAL).
  auto bad_question = c.call(qa(scene, "what is \xff\xfe here?"));
  EXPECT_EQ(bad_question.error(), wire::INVALID_ARGUMENT) << bad_question.error_message();
  EXPECT_EQ(bad_question.error_field(), "qa.question");
  EXPECT_NE(bad_question.error_message().find("byte offset 8"), std::string::npos) << bad_question.error_message();
  auto bad_situation = qa(scene, "what is on my left?");
  bad_situation.qa().situation("I stand by the \xc0\xaf sink");  // an overlong '/'
  EXPECT_EQ(c.call(bad_situation).error_field(), "qa.situation");
  g.ground().proposals_world({});
  g.ground().description("the chair \xed\xa0\x80");  // a UTF-16 surrogate
  EXPECT_EQ(c.call(g).error_field(), "ground.description");
  auto missing = c.call(qa("scene-does-not-exist", "hello?"));
  EXPECT_EQ(missing.error(), wire::NOT_FOUND);
  EXPECT_EQ(missing.error_field(), "qa.scene_id");
  EXPECT_EQ(server.stop(SIGINT), 0);
}

TEST(ServerE2E, EightConcurrentClientsNeverSeeEachOthersReplies) {
  const int domain = 112;
  ServerProcess server(server_binary(), server_args(domain));
  std::string scene;
  {
    TestClient c(domain, "setup");
    wait_ready(c, 60s, &server);
    scene = upload_scene(c, 6);
  }
  const int clients = 8, per_client = 12;
  std::atomic<int> ok{0}, wrong{0}, foreign{0}, failures{0};
  std::vector<std::thread> threads;
  for (int k = 0; k < clients; ++k)
    threads.emplace_back([&, k] {
      try {
        TestClient c(domain, "client-" + std::to_string(k));
        c.wait_for_server(20s);
        std::vector<std::pair<std::uint64_t, std::string>> sent;
        for (int i = 0; i < per_client; ++i) {
          const std::string q = "client " + std::to_string(k) + " question " + std::to_string(i);
          auto req = qa(scene, q);
          sent.emplace_back(c.send(req), q);
        }
        for (auto& [seq, q] : sent) {
          auto r = c.wait(seq, 60s);
          if (!r) {
            ++failures;
            continue;
          }
          if (r->error() == wire::OK && r->qa().answer() == "re: " + q && r->client_id() == c.id() && r->seq() == seq)
            ++ok;
          else
            ++wrong;
        }
        foreign += static_cast<int>(c.foreign_replies());
      } catch (const std::exception& e) {
        ++failures;
        ADD_FAILURE() << e.what();
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok.load(), clients * per_client);
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_EQ(foreign.load(), 0);
  EXPECT_EQ(failures.load(), 0);
  EXPECT_EQ(server.stop(), 0);
}

TEST(ServerE2E, QueueFullDeadlineAndSupersessionUnderLoad) {
  const int domain = 113;
  // A slow engine (2 ms per token) and a tiny queue: the load below cannot fit.
  ServerProcess server(server_binary(), server_args(domain, {"--max-queue", "2", "--max-active", "1", "--token-budget", "64"}),
                       {"INSIGHTMAP_TEST_ENGINE_US_PER_TOKEN=2000"});
  TestClient c(domain, "load");
  wait_ready(c, 60s, &server);
  const auto scene = upload_scene(c, 4);
  std::vector<std::uint64_t> seqs;
  for (int i = 0; i < 12; ++i) {
    const std::string q = std::to_string(i) + " q";
    auto req = qa(scene, q);
    seqs.push_back(c.send(req));
  }
  int ok = 0, rejected = 0;
  for (auto s : seqs) {
    auto r = c.wait(s, 60s);
    ASSERT_TRUE(r) << "no reply to " << s;
    if (r->error() == wire::OK) ++ok;
    if (r->error() == wire::REJECTED) {
      ++rejected;
      EXPECT_GT(r->retry_after_ms(), 0u);
      EXPECT_NE(r->error_message().find("queue is full"), std::string::npos) << r->error_message();
    }
  }
  EXPECT_EQ(ok + rejected, 12);
  EXPECT_GT(rejected, 0);
  EXPECT_GE(ok, 2);

  // Deadline: 1 ms cannot be met by a scene question on this engine.
  auto late = qa(scene, "too late");
  late.deadline_ms(1);
  auto lr = c.call(late);
  EXPECT_EQ(lr.error(), wire::EXPIRED) << protocol::to_string(lr.error()) << " " << lr.error_message();

  // Supersession: acts on one session sent back to back; only the newest is answered OK.
  const auto session = open_session(c);
  auto first = c.call(observe_act(session, 0), 30s, true);
  ASSERT_EQ(first.error(), wire::OK) << first.error_message();
  std::vector<std::uint64_t> acts;
  for (int i = 0; i < 4; ++i) {
    auto a = make_request(wire::REQ_ACT);
    a.act().session_id(session);
    acts.push_back(c.send(a));
  }
  int superseded = 0, act_ok = 0;
  for (std::size_t i = 0; i < acts.size(); ++i) {
    auto r = c.wait(acts[i], 30s);
    ASSERT_TRUE(r);
    superseded += r->error() == wire::SUPERSEDED;
    act_ok += r->error() == wire::OK;
    if (i + 1 == acts.size()) {
      EXPECT_EQ(r->error(), wire::OK) << "the newest act is served";
    }
  }
  EXPECT_EQ(act_ok, 1);
  EXPECT_EQ(superseded, 3);
  auto st = c.call(make_request(wire::REQ_STATUS));
  EXPECT_EQ(status_counter(st, "insightmap_requests_total{task=\"qa\",outcome=\"rejected\"}"), rejected);
  EXPECT_EQ(status_counter(st, "insightmap_requests_total{task=\"qa\",outcome=\"expired\"}"), 1);
  EXPECT_EQ(status_counter(st, "insightmap_requests_total{task=\"nav\",outcome=\"superseded\"}"), 3);
  EXPECT_EQ(server.stop(), 0);
}

TEST(ServerE2E, MalformedFramesAreInvalidArgumentWhileOthersCarryOn) {
  const int domain = 114;
  ServerProcess server(server_binary(), server_args(domain));
  TestClient bad(domain, "bad-robot");
  wait_ready(bad, 60s, &server);
  const auto bad_session = open_session(bad);

  std::atomic<bool> stop{false};
  std::atomic<int> good_ok{0}, good_fail{0};
  std::thread good([&] {
    TestClient c(domain, "good-robot");
    c.wait_for_server(20s);
    const auto s = open_session(c);
    for (std::uint32_t t = 0; !stop && t < 200; ++t) {
      auto r = c.call(observe_act(s, t), 30s, true);
      (r.error() == wire::OK ? good_ok : good_fail)++;
    }
  });

  // The malformed frames go out while the good robot is mid-episode.
  for (int i = 0; i < 300 && good_ok.load() == 0; ++i) std::this_thread::sleep_for(100ms);
  if (good_ok.load() == 0) {
    stop = true;
    good.join();
    FAIL() << "the good robot never got going";
  }
  auto expect_invalid = [&](wire::Request req, const std::string& field) {
    auto r = bad.call(req, 30s, true);
    EXPECT_EQ(r.error(), wire::INVALID_ARGUMENT) << field << ": " << r.error_message();
    EXPECT_EQ(r.error_field(), field) << r.error_message();
  };
  // Wrong size: raw RGB with too few bytes.
  auto wrong = observe_act(bad_session, 0);
  {
    cv::Mat rgb(48, 64, CV_8UC3, cv::Scalar(1, 2, 3));
    auto img = protocol::encode_rgb(rgb, wire::ENC_RAW_RGB8);
    img.data().resize(img.data().size() - 5);
    wrong.observe().frame().rgb(img);
  }
  expect_invalid(wrong, "observe.frame.rgb.data");
  // Frame of another size than the session camera.
  auto other = observe_act(bad_session, 0);
  other.observe().frame(test_frame(0, Eigen::Vector3f::Zero(), 3.0f, 32, 24));
  expect_invalid(other, "observe.frame.rgb.width");
  auto shorter = observe_act(bad_session, 0);
  shorter.observe().frame(test_frame(0, Eigen::Vector3f::Zero(), 3.0f, 64, 24));
  expect_invalid(shorter, "observe.frame.rgb.height");
  // NaN depth.
  auto nan = observe_act(bad_session, 0);
  {
    cv::Mat d(48, 64, CV_32FC1, cv::Scalar(2.0f));
    d.at<float>(10, 20) = std::numeric_limits<float>::quiet_NaN();
    nan.observe().frame().depth(protocol::encode_depth(d, wire::ENC_RAW_DEPTH_F32));
  }
  expect_invalid(nan, "observe.frame.depth.data");
  // Non-unit quaternion.
  auto quat = observe_act(bad_session, 0);
  quat.observe().frame().T_world_cam().orientation({1.0, 0.5, 0.0, 0.0});
  expect_invalid(quat, "observe.frame.T_world_cam.orientation");
  // Wrong protocol version, bad intrinsics, unknown session.
  auto version = make_request(wire::REQ_STATUS);
  version.protocol_version(99);
  auto vr = bad.call(version);
  EXPECT_EQ(vr.error(), wire::INVALID_ARGUMENT);
  EXPECT_EQ(vr.error_field(), "protocol_version");
  auto intr = make_request(wire::REQ_OPEN_SESSION);
  intr.open_session().instruction("go");
  intr.open_session().intrinsics(test_intrinsics());
  intr.open_session().intrinsics().fx(-1.0f);
  auto ir = bad.call(intr);
  EXPECT_EQ(ir.error(), wire::INVALID_ARGUMENT);
  EXPECT_EQ(ir.error_field(), "open_session.intrinsics.fx");
  // Limits a client cannot raise (issue 18): each named, with the limit in the message.
  auto long_deadline = observe_act(bad_session, 0);
  long_deadline.deadline_ms(3'600'000);
  expect_invalid(long_deadline, "deadline_ms");
  auto steps = intr;
  steps.open_session().intrinsics(test_intrinsics());
  steps.open_session().options().max_steps(1'000'000);
  expect_invalid(steps, "open_session.options.max_steps");
  auto idle = intr;
  idle.open_session().intrinsics(test_intrinsics());
  idle.open_session().options().idle_timeout_ms(86'400'000);
  expect_invalid(idle, "open_session.options.idle_timeout_ms");
  auto many_views = make_request(wire::REQ_UPLOAD_SCENE);
  many_views.upload_scene().views().resize(65);
  auto mv = bad.call(many_views);
  EXPECT_EQ(mv.error(), wire::INVALID_ARGUMENT);
  EXPECT_EQ(mv.error_field(), "upload_scene.views");
  EXPECT_NE(mv.error_message().find("the limit is 64"), std::string::npos) << mv.error_message();
  auto hs = bad.call(make_request(wire::REQ_HANDSHAKE));
  EXPECT_EQ(hs.handshake().limits().max_scene_views(), 64u) << "the handshake advertises what uploads may carry";
  auto many_boxes = make_request(wire::REQ_GROUND);
  many_boxes.ground().scene_id("any");
  many_boxes.ground().description("the chair");
  many_boxes.ground().proposals_world().resize(257);
  expect_invalid(many_boxes, "ground.proposals_world");
  auto unknown = observe_act("nav-0-nope", 0);
  auto ur = bad.call(unknown, 30s, true);
  EXPECT_EQ(ur.error(), wire::NOT_FOUND);
  EXPECT_EQ(ur.error_field(), "observe.session_id");
  // After all that, the bad robot's own session still works.
  auto fine = bad.call(observe_act(bad_session, 0), 30s, true);
  EXPECT_EQ(fine.error(), wire::OK) << fine.error_message();

  // ... and it keeps being served afterwards.
  const int before = good_ok.load();
  for (int i = 0; i < 300 && good_ok.load() < before + 3; ++i) std::this_thread::sleep_for(100ms);
  stop = true;
  good.join();
  EXPECT_GT(good_ok.load(), 0);
  EXPECT_EQ(good_fail.load(), 0);
  EXPECT_EQ(bad.foreign_replies(), 0u);
  EXPECT_EQ(server.stop(), 0);
}

TEST(ServerE2E, BoundedModeExitsByItselfAfterNReplies) {
  const int domain = 115;
  ServerProcess server(server_binary(), server_args(domain, {"--requests", "3"}));
  TestClient c(domain, "bounded");
  wait_ready(c, 60s, &server);
  const auto scene = upload_scene(c, 3);  // 1
  EXPECT_EQ(c.call(qa(scene, "one?")).error(), wire::OK);  // 2
  EXPECT_EQ(c.call(qa(scene, "two?")).error(), wire::OK);  // 3
  EXPECT_EQ(server.wait(30s), 0);
}

TEST(ServerE2E, BadFlagsExitNonZeroWithOneLineReason) {
  ServerProcess bad_domain(server_binary(), {"--domain", "999", "--metrics-port", "-1"});
  EXPECT_EQ(bad_domain.wait(20s), 1);
  ServerProcess bad_qos(server_binary(), {"--qos", "carrier-pigeon", "--metrics-port", "-1"});
  EXPECT_EQ(bad_qos.wait(20s), 1);
}

// Issue 18: the transport answers while the engine loads. Every request kind a client can send
// during LOADING gets an answer (status/handshake: LOADING; cancel and model work: REJECTED with a
// retry-after) and none of them touches the scheduler before it exists.
TEST(ServerE2E, RequestsDuringModelLoadAreAnsweredAndNeverCrashTheServer) {
  const int domain = 124;
  ServerProcess server(server_binary(), server_args(domain), {"INSIGHTMAP_TEST_ENGINE_LOAD_MS=6000"});
  TestClient c(domain, "early-bird");
  ASSERT_TRUE(c.wait_for_server(20s));

  auto status = c.call(make_request(wire::REQ_STATUS), 10s);
  ASSERT_EQ(status.error(), wire::OK) << status.error_message();
  ASSERT_EQ(status.status().health(), wire::LOADING) << "the 6 s load should still be running";
  EXPECT_TRUE(status.status().queues().empty());
  auto hs = c.call(make_request(wire::REQ_HANDSHAKE), 10s);
  EXPECT_EQ(hs.error(), wire::OK) << hs.error_message();
  EXPECT_TRUE(hs.handshake().model().name().empty());

  auto cancel = make_request(wire::REQ_CANCEL);
  cancel.cancel().seq(1);
  auto cr = c.call(cancel, 10s);
  EXPECT_EQ(cr.error(), wire::REJECTED) << cr.error_message();
  EXPECT_GT(cr.retry_after_ms(), 0u);
  auto reload = make_request(wire::REQ_RELOAD);
  auto rr = c.call(reload, 10s);
  EXPECT_EQ(rr.error(), wire::REJECTED) << rr.error_message();
  // A status storm while the main thread publishes the scheduler (the race of on_status).
  for (int i = 0; i < 20; ++i) {
    auto s = c.call(make_request(wire::REQ_STATUS), 10s);
    EXPECT_EQ(s.error(), wire::OK);
    auto k = make_request(wire::REQ_CANCEL);
    k.cancel().seq(1);
    auto kr = c.call(k, 10s);
    EXPECT_TRUE(kr.error() == wire::REJECTED || kr.error() == wire::NOT_FOUND) << kr.error_message();
    std::this_thread::sleep_for(100ms);
  }
  ASSERT_TRUE(server.running()) << "the server died on a request during LOADING";
  wait_ready(c, 60s, &server);
  // The second wall against decompression bombs: OpenCV only reads OPENCV_IO_MAX_IMAGE_PIXELS when
  // its library loads, so the server must be running with it in its environment, at the limit its
  // handshake advertises.
  {
    auto h = c.call(make_request(wire::REQ_HANDSHAKE), 10s);
    const auto pixels = static_cast<std::uint64_t>(h.handshake().limits().max_image_width()) *
                        h.handshake().limits().max_image_height();
    std::ifstream env("/proc/" + std::to_string(server.pid()) + "/environ", std::ios::binary);
    std::string all((std::istreambuf_iterator<char>(env)), std::istreambuf_iterator<char>());
    std::replace(all.begin(), all.end(), '\0', '\n');
    EXPECT_NE(("\n" + all).find("\nOPENCV_IO_MAX_IMAGE_PIXELS=" + std::to_string(pixels) + "\n"), std::string::npos)
        << "the server's environment:\n" << all;
  }
  auto k = make_request(wire::REQ_CANCEL);
  k.cancel().seq(12345);
  auto kr = c.call(k, 10s);
  EXPECT_EQ(kr.error(), wire::NOT_FOUND) << kr.error_message();
  EXPECT_EQ(kr.error_field(), "cancel.seq");
  EXPECT_EQ(server.stop(), 0);
}
