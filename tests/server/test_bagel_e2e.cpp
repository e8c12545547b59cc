// End-to-end with the REAL engine: the insightmapd binary (BAGEL engine, tasks layouts, prefix KV
// cache, batched greedy decode) serving a randomly initialised tiny checkpoint that insightmapd
// itself writes (--random-init configs/server/random-tiny-model.json: hidden 64, 2 layers), over
// loopback DDS. A random model's words are arbitrary, so the tests assert what does not depend on
// them: every reply is the one its request asked for, the reply text and its parse agree (parsed
// here again with the same tasks parsers), token counts (prefill once per prefix), determinism
// (greedy: the same question on the same scene gets the same answer, alone or batched with others),
// and errors naming the field. Domains 118-123 (tests/server/CMakeLists.txt).
#include "test_client.hpp"

#include "insightmap/protocol/wire.hpp"
#include "insightmap/tasks/actions.hpp"
#include "insightmap/tasks/grounding.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <map>
#include <thread>

using namespace insightmap;
using namespace insightmap::server::test_support;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

namespace {

const std::string kCheckpoint =
    (fs::temp_directory_path() / ("im_bagel_e2e_" + std::to_string(::getpid()))).string();

class CheckpointDir : public ::testing::Environment {
 public:
  void TearDown() override { fs::remove_all(kCheckpoint); }
};
const auto* const kEnv = ::testing::AddGlobalTestEnvironment(new CheckpointDir);

std::vector<std::string> args(int domain, std::vector<std::string> extra = {}, int idle_s = 120) {
  std::vector<std::string> a{"--domain", std::to_string(domain), "--qos", "localhost", "--metrics-port", "-1",
                             "--exit-after-idle", std::to_string(idle_s), "--log-level", "warn", "--checkpoint", kCheckpoint,
                             "--random-init", INSIGHTMAP_RANDOM_MODEL_CONFIG};
  a.insert(a.end(), extra.begin(), extra.end());
  return a;
}

std::string open_session(TestClient& c, const std::string& instruction = "walk past the sofa to the kitchen") {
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

std::string upload_scene(TestClient& c, int views) {
  auto req = make_request(wire::REQ_UPLOAD_SCENE);
  for (int i = 0; i < views; ++i)
    req.upload_scene().views().push_back(
        test_scene_view(Eigen::Vector3f(0.5f * static_cast<float>(i % 4), 0.5f * static_cast<float>(i / 4), 1.2f),
                        static_cast<float>(i) * 0.785f));
  auto r = c.call(req, 60s);
  EXPECT_EQ(r.error(), wire::OK) << r.error_field() << ": " << r.error_message();
  return r.scene().scene_id();
}

wire::Request qa(const std::string& scene, const std::string& question) {
  auto req = make_request(wire::REQ_QA);
  req.qa().scene_id(scene);
  req.qa().question(question);
  return req;
}

// The wire action of a macro-action text, as the engine must have parsed it.
int expected_action(const std::string& text) {
  const auto p = tasks::parse_macro_action(text, tasks::MacroConfig{});
  return p.ok ? static_cast<int>(p.action.type) : static_cast<int>(wire::ACT_UNPARSED);
}

}  // namespace

TEST(BagelE2E, NavigationEpisodeWithTheRealModel) {
  const int domain = 118;
  ServerProcess server(INSIGHTMAPD_BINARY, args(domain));
  TestClient c(domain, "bagel-robot");
  wait_ready(c, 90s, &server);
  auto st0 = c.call(make_request(wire::REQ_STATUS));
  EXPECT_EQ(st0.status().model().checkpoint(), kCheckpoint);
  EXPECT_EQ(st0.status().model().hidden_size(), 64u);
  EXPECT_FALSE(st0.status().model().trained());

  const auto session = open_session(c);
  ASSERT_FALSE(session.empty());
  const int steps = 8;
  double client_ms = 0, server_ms = 0;
  std::uint64_t prev_prefill = 0;
  for (int t = 0; t < steps; ++t) {
    const auto t0 = std::chrono::steady_clock::now();
    auto r = c.call(observe_act(session, static_cast<std::uint32_t>(t)), 60s, /*frames=*/true);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_EQ(r.error(), wire::OK) << "step " << t << ": " << r.error_field() << " " << r.error_message();
    EXPECT_EQ(r.act().session_id(), session);
    EXPECT_EQ(r.act().step(), static_cast<std::uint32_t>(t));
    // The reply's action is the tasks parser's reading of the reply's own text.
    EXPECT_EQ(static_cast<int>(r.act().action()), expected_action(r.act().action_text())) << r.act().action_text();
    EXPECT_GT(r.timings().prefill_tokens(), 0u);
    EXPECT_GE(r.timings().decode_tokens(), 1u);
    EXPECT_LE(r.timings().decode_tokens(), 48u);  // scheduler.max_new_tokens
    // The episode's prefix (the instruction) is prefilled once; later steps start from its KV copy.
    // The context grows with the history (one more view per step until max_history_views).
    if (t > 0) {
      EXPECT_GT(r.timings().cached_prefix_tokens(), 0u) << "step " << t;
      EXPECT_GT(r.timings().prefill_tokens() + r.timings().cached_prefix_tokens(), prev_prefill);
    }
    prev_prefill = r.timings().prefill_tokens() + r.timings().cached_prefix_tokens();
    const cv::Mat map = protocol::decode_rgb(r.act().map_image(), "map");
    EXPECT_EQ(map.cols, 64);  // session.map_px: m_t drawn by tasks::NavMemory
    client_ms += ms;
    server_ms += r.timings().total_ms();
  }
  std::printf("[bagel-nav] steps=%d mean per step: client round trip %.1f ms, server total %.1f ms\n", steps,
              client_ms / steps, server_ms / steps);

  // Imagine: m_{t+1} generated by the flow and decoded by the VAE at the checkpoint's map_vae size.
  auto im = make_request(wire::REQ_IMAGINE);
  im.imagine().session_id(session);
  im.imagine().action_text("move forward 50 cm");
  auto imr = c.call(im, 60s);
  ASSERT_EQ(imr.error(), wire::OK) << imr.error_message();
  const cv::Mat next = protocol::decode_rgb(imr.imagine().map_image(), "imagine.map_image");
  EXPECT_EQ(next.cols, 32);  // TaskConfig::map_vae fitted to the tiny model's max_latent_size 8 x stride 4
  EXPECT_EQ(next.rows, 32);
  cv::Scalar mean, sd;
  cv::meanStdDev(next, mean, sd);
  EXPECT_GT(sd[0] + sd[1] + sd[2], 0.0) << "the decoded map is not a constant image";

  // Greedy decoding is deterministic: the same memory gives the same action text.
  auto a1 = make_request(wire::REQ_ACT);
  a1.act().session_id(session);
  auto r1 = c.call(a1, 60s);
  auto a2 = make_request(wire::REQ_ACT);
  a2.act().session_id(session);
  auto r2 = c.call(a2, 60s);
  ASSERT_EQ(r1.error(), wire::OK) << r1.error_message();
  ASSERT_EQ(r2.error(), wire::OK) << r2.error_message();
  EXPECT_EQ(r1.act().action_text(), r2.act().action_text());
  EXPECT_EQ(c.foreign_replies(), 0u);
  EXPECT_EQ(server.stop(SIGTERM), 0);
}

// Served with bfloat16 decode weights (--decode-weights bf16, the fast decoding mode): the same
// guarantees as float32.
TEST(BagelE2E, QaAndGroundingWithAndWithoutProposals) {
  const int domain = 119;
  ServerProcess server(INSIGHTMAPD_BINARY, args(domain, {"--decode-weights", "bf16"}));
  TestClient c(domain, "bagel-qa");
  wait_ready(c, 90s, &server);
  const int views = 10;
  const auto scene = upload_scene(c, views);
  auto first = c.call(qa(scene, "what colour is the sofa?"), 60s);
  ASSERT_EQ(first.error(), wire::OK) << first.error_message();
  auto again = c.call(qa(scene, "what colour is the sofa?"), 60s);
  ASSERT_EQ(again.error(), wire::OK) << again.error_message();
  EXPECT_EQ(again.qa().answer(), first.qa().answer()) << "greedy: same scene, same question, same answer";
  // The scene prefix (views + map) was prefilled by the first question (its prefill counts it) and
  // came from the cache for the second: only the question was prefilled.
  EXPECT_GT(again.timings().cached_prefix_tokens(), 0u);
  EXPECT_LT(again.timings().prefill_tokens(), first.timings().prefill_tokens());
  EXPECT_EQ(again.timings().prefill_tokens() + again.timings().cached_prefix_tokens(), first.timings().prefill_tokens());
  auto sq = qa(scene, "what is on my left?");
  sq.qa().situation("I am standing by the sink, facing the door.");
  auto sr = c.call(sq, 60s);
  ASSERT_EQ(sr.error(), wire::OK) << sr.error_message();
  EXPECT_EQ(sr.timings().cached_prefix_tokens(), again.timings().cached_prefix_tokens());

  // Grounding: a random model rarely writes a well-formed box. Whatever it wrote, the server either
  // answers with the box the tasks parser reads from the text (frame a view, box in the world) or
  // says the text is not a box, quoting it.
  auto check_ground = [&](const wire::Reply& r, bool with_proposals) {
    if (r.error() == wire::OK) {
      const auto p = tasks::parse_grounding(r.ground().box_text(), {views});
      ASSERT_TRUE(p.ok) << r.ground().box_text();
      EXPECT_LT(r.ground().frame_index(), static_cast<std::uint32_t>(views));
      EXPECT_EQ(r.ground().refined(), with_proposals);
      if (with_proposals) {
        EXPECT_LT(r.ground().proposal_index(), 2u);
      }
    } else {
      EXPECT_EQ(r.error(), wire::INTERNAL) << r.error_message();
      EXPECT_NE(r.error_message().find("not a box"), std::string::npos) << r.error_message();
    }
  };
  auto g = make_request(wire::REQ_GROUND);
  g.ground().scene_id(scene);
  g.ground().description("the red chair next to the table");
  g.ground().return_map(true);
  auto gr = c.call(g, 60s);
  check_ground(gr, false);
  wire::Box3 a, b;
  a.center({50.0f, 50.0f, 0.5f});
  a.size({0.5f, 0.5f, 0.5f});
  b.center({1.0f, 0.5f, 0.8f});
  b.size({0.4f, 0.5f, 0.6f});
  g.ground().proposals_world({a, b});
  auto pr = c.call(g, 60s);
  check_ground(pr, true);
  EXPECT_EQ(pr.ground().box_text(), gr.ground().box_text()) << "proposals do not change the model's text";
  wire::Box3 bad;
  bad.size({0.0f, 1.0f, 1.0f});
  g.ground().proposals_world({b, bad});
  auto br = c.call(g);
  EXPECT_EQ(br.error(), wire::INVALID_ARGUMENT);
  EXPECT_EQ(br.error_field(), "ground.proposals_world[1].size");
  EXPECT_EQ(server.stop(SIGINT), 0);
}

TEST(BagelE2E, EightConcurrentClientsGetTheirOwnAnswers) {
  const int domain = 120;
  ServerProcess server(INSIGHTMAPD_BINARY, args(domain));
  std::string scene;
  const int clients = 8, per_client = 5;
  auto question = [](int k, int i) { return "is there a chair near location " + std::to_string((k + i) % 8 + 1) + "?"; };
  std::map<std::string, std::string> reference;  // answer to each question asked alone
  {
    TestClient c(domain, "setup");
    wait_ready(c, 90s, &server);
    scene = upload_scene(c, 6);
    for (int k = 0; k < 8; ++k) {
      auto r = c.call(qa(scene, question(k, 0)), 60s);
      ASSERT_EQ(r.error(), wire::OK) << r.error_message();
      reference[question(k, 0)] = r.qa().answer();
    }
  }
  std::atomic<int> ok{0}, wrong{0}, foreign{0}, failures{0};
  std::vector<std::thread> threads;
  for (int k = 0; k < clients; ++k)
    threads.emplace_back([&, k] {
      try {
        TestClient c(domain, "client-" + std::to_string(k));
        c.wait_for_server(20s);
        std::vector<std::pair<std::uint64_t, std::string>> sent;
        for (int i = 0; i < per_client; ++i) {
          auto req = qa(scene, question(k, i));
          sent.emplace_back(c.send(req), question(k, i));
        }
        for (auto& [seq, q] : sent) {
          auto r = c.wait(seq, 120s);
          if (!r) {
            ++failures;
            continue;
          }
          const bool mine = r->client_id() == c.id() && r->seq() == seq;
          if (mine && r->error() == wire::OK && r->qa().answer() == reference.at(q))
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

TEST(BagelE2E, MalformedFramesAreNamedWhileAnotherRobotCarriesOn) {
  const int domain = 121;
  ServerProcess server(INSIGHTMAPD_BINARY, args(domain));
  TestClient bad(domain, "bad-robot");
  wait_ready(bad, 90s, &server);
  const auto bad_session = open_session(bad);
  std::atomic<bool> stop{false};
  std::atomic<int> good_ok{0}, good_fail{0};
  std::thread good([&] {
    TestClient c(domain, "good-robot");
    c.wait_for_server(20s);
    const auto s = open_session(c);
    for (std::uint32_t t = 0; !stop && t < 60; ++t) {
      auto r = c.call(observe_act(s, t), 60s, true);
      (r.error() == wire::OK ? good_ok : good_fail)++;
    }
  });
  for (int i = 0; i < 300 && good_ok.load() == 0; ++i) std::this_thread::sleep_for(100ms);
  auto expect_invalid = [&](wire::Request req, const std::string& field) {
    auto r = bad.call(req, 30s, true);
    EXPECT_EQ(r.error(), wire::INVALID_ARGUMENT) << field << ": " << r.error_message();
    EXPECT_EQ(r.error_field(), field) << r.error_message();
  };
  auto wrong = observe_act(bad_session, 0);
  {
    cv::Mat rgb(48, 64, CV_8UC3, cv::Scalar(1, 2, 3));
    auto img = protocol::encode_rgb(rgb, wire::ENC_RAW_RGB8);
    img.data().resize(img.data().size() - 5);
    wrong.observe().frame().rgb(img);
  }
  expect_invalid(wrong, "observe.frame.rgb.data");
  auto other = observe_act(bad_session, 0);
  other.observe().frame(test_frame(0, Eigen::Vector3f::Zero(), 3.0f, 32, 24));
  expect_invalid(other, "observe.frame.rgb.width");
  auto nan = observe_act(bad_session, 0);
  {
    cv::Mat d(48, 64, CV_32FC1, cv::Scalar(2.0f));
    d.at<float>(10, 20) = std::numeric_limits<float>::quiet_NaN();
    nan.observe().frame().depth(protocol::encode_depth(d, wire::ENC_RAW_DEPTH_F32));
  }
  expect_invalid(nan, "observe.frame.depth.data");
  auto quat = observe_act(bad_session, 0);
  quat.observe().frame().T_world_cam().orientation({1.0, 0.5, 0.0, 0.0});
  expect_invalid(quat, "observe.frame.T_world_cam.orientation");
  auto fine = bad.call(observe_act(bad_session, 0), 60s, true);
  EXPECT_EQ(fine.error(), wire::OK) << fine.error_message();
  const int before = good_ok.load();
  for (int i = 0; i < 300 && good_ok.load() < before + 2; ++i) std::this_thread::sleep_for(100ms);
  stop = true;
  good.join();
  EXPECT_GE(good_ok.load(), before + 2) << "the good robot kept being served";
  EXPECT_EQ(good_fail.load(), 0);
  EXPECT_EQ(bad.foreign_replies(), 0u);
  EXPECT_EQ(server.stop(), 0);
}

namespace {
struct BatchRun {
  double seconds = 0;
  wire::Reply status;
  int ok = 0;
  std::vector<std::string> answers;
};
BatchRun batch_qa(int domain, bool cache, int n) {
  // 100 questions queued at once: without the cache the last ones wait for 99 prefixes, longer
  // than the default 30 s deadline on a loaded 2-core machine.
  std::vector<std::string> extra{"--max-queue", "128", "--deadline-ms", "600000"};
  if (!cache) extra.push_back("--no-prefix-cache");
  // Idle = no new request: all 100 are sent at once, and the uncached run may answer for minutes.
  ServerProcess server(INSIGHTMAPD_BINARY, args(domain, extra, 900));
  TestClient c(domain, cache ? "batch-cached" : "batch-uncached");
  wait_ready(c, 90s, &server);
  const auto scene = upload_scene(c, 16);
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::uint64_t> seqs;
  for (int i = 0; i < n; ++i) {
    auto q = qa(scene, "is there a chair near location " + std::to_string(i % 16 + 1) + "?");
    seqs.push_back(c.send(q));
  }
  BatchRun out;
  for (auto s : seqs) {
    auto r = c.wait(s, 300s);
    EXPECT_TRUE(r) << "no reply to seq " << s;
    if (r && r->error() == wire::OK) ++out.ok;
    out.answers.push_back(r ? r->qa().answer() : "<none>");
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  out.status = c.call(make_request(wire::REQ_STATUS));
  EXPECT_EQ(server.stop(), 0);
  return out;
}
}  // namespace

TEST(BagelE2E, BatchQaComputesTheScenePrefixOnce) {
  const int n = 100;
  const auto cached = batch_qa(122, true, n);
  const auto uncached = batch_qa(123, false, n);
  ASSERT_EQ(cached.ok, n);
  ASSERT_EQ(uncached.ok, n);
  const auto& cs = cached.status.status();
  const auto& us = uncached.status.status();
  EXPECT_EQ(cs.prefix_builds_total(), 1u);
  ASSERT_GT(cs.cached_prefix_tokens_total(), 0u);
  const std::uint64_t prefix = cs.cached_prefix_tokens_total() / (n - 1);
  EXPECT_EQ(cs.cached_prefix_tokens_total(), prefix * (n - 1));
  EXPECT_EQ(us.prefix_builds_total(), 0u);
  EXPECT_EQ(us.cached_prefix_tokens_total(), 0u);
  // Without the cache every question prefills the whole prefix again; with it, 99 of 100 do not.
  EXPECT_EQ(us.prefill_tokens_total(), cs.prefill_tokens_total() + (n - 1) * prefix);
  // The cache changes the work, not the answers.
  EXPECT_EQ(cached.answers, uncached.answers);
  std::printf("[bagel-batch-qa] questions=%d prefix_tokens=%llu prefill_tokens cached=%llu uncached=%llu "
              "wall cached=%.3fs uncached=%.3fs ratio=%.2fx\n",
              n, static_cast<unsigned long long>(prefix), static_cast<unsigned long long>(cs.prefill_tokens_total()),
              static_cast<unsigned long long>(us.prefill_tokens_total()), cached.seconds, uncached.seconds,
              uncached.seconds / cached.seconds);
}
