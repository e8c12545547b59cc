// The scheduler in-process with the test engine: priorities, bounded queues, deadlines,
// supersession, cancellation, prefix caching, batching and reload. Every accepted job must be
// answered exactly once.
#include "insightmap/server/config.hpp"
#include "insightmap/server/scheduler.hpp"
#include "test_engine.hpp"

#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

using namespace insightmap::server;

namespace {

struct Collector {
  std::mutex m;
  std::condition_variable cv;
  std::vector<std::pair<std::string, JobResult>> done;
  std::function<void(JobResult)> cb(const std::string& name) {
    return [this, name](JobResult r) {
      std::lock_guard<std::mutex> lock(m);
      done.emplace_back(name, std::move(r));
      cv.notify_all();
    };
  }
  bool wait_for(std::size_t n, std::chrono::milliseconds t = std::chrono::seconds(20)) {
    std::unique_lock<std::mutex> lock(m);
    return cv.wait_for(lock, t, [&] { return done.size() >= n; });
  }
  const JobResult* find(const std::string& name) {
    std::lock_guard<std::mutex> lock(m);
    for (auto& [k, r] : done)
      if (k == name) return &r;
    return nullptr;
  }
};

std::shared_ptr<SceneData> scene(int views) {
  auto s = std::make_shared<SceneData>();
  s->id = "scene-test";
  for (int i = 0; i < views; ++i) {
    View v;
    v.rgb = cv::Mat(8, 8, CV_8UC3, cv::Scalar(i, i, i));
    v.label = i + 1;
    s->views.push_back(v);
  }
  return s;
}

Job qa_job(const std::string& client, std::uint64_t seq, std::shared_ptr<const SceneData> sc, Collector& c,
           Priority p = Priority::batch) {
  Job j;
  j.key = {client, seq};
  j.priority = p;
  j.request.task = Task::qa;
  j.request.scene = std::move(sc);
  j.request.text = "question " + std::to_string(seq);
  j.on_done = c.cb(client + "#" + std::to_string(seq));
  return j;
}

Job nav_job(const std::string& session, std::uint64_t seq, Collector& c) {
  Job j;
  j.key = {"robot", seq};
  j.priority = Priority::interactive;
  j.latest_only_key = session;
  j.request.task = Task::nav;
  auto snap = std::make_shared<NavSnapshot>();
  snap->session_id = session;
  snap->instruction = "go to the kitchen";
  snap->step = static_cast<std::uint32_t>(seq);
  j.request.nav = snap;
  j.on_done = c.cb("robot#" + std::to_string(seq));
  return j;
}

std::unique_ptr<Engine> engine(double us = 5.0) {
  test_support::TestEngineConfig c;
  c.us_per_token = us;
  return test_support::make_test_engine(c);
}

}  // namespace

TEST(Scheduler, AnswersEveryJobAndSharesTheScenePrefix) {
  Metrics metrics;
  SchedulerConfig cfg;
  Scheduler s(engine(), cfg, metrics);
  s.start();
  Collector c;
  auto sc = scene(6);
  const int n = 30;
  for (int i = 1; i <= n; ++i) ASSERT_EQ(s.submit(qa_job("a", i, sc, c)).status, SubmitStatus::accepted);
  ASSERT_TRUE(c.wait_for(n));
  for (auto& [k, r] : c.done) {
    EXPECT_EQ(r.outcome, Outcome::ok) << k << ": " << r.message;
    EXPECT_EQ(r.result.text, "re: question " + k.substr(2));
  }
  const auto st = s.stats();
  const std::size_t prefix = (6 + 1) * 16 + 20;  // test engine: 16 tokens per view + map, 20 intro
  EXPECT_EQ(st.prefix_builds, 1u);
  EXPECT_EQ(st.cached_prefix_tokens, (n - 1) * prefix);
  EXPECT_GT(st.max_batch, 1u) << "requests should have been batched";
  EXPECT_EQ(metrics.get("insightmap_requests_total", "task=\"qa\",outcome=\"ok\""), n);
}

TEST(Scheduler, WithoutPrefixCacheEveryRequestPrefillsTheScene) {
  Metrics metrics;
  SchedulerConfig cfg;
  cfg.prefix_cache = false;
  Scheduler s(engine(), cfg, metrics);
  s.start();
  Collector c;
  auto sc = scene(6);
  for (int i = 1; i <= 10; ++i) s.submit(qa_job("a", i, sc, c));
  ASSERT_TRUE(c.wait_for(10));
  const auto st = s.stats();
  EXPECT_EQ(st.prefix_builds, 0u);
  EXPECT_EQ(st.cached_prefix_tokens, 0u);
  EXPECT_GE(st.prefill_tokens, 10u * ((6 + 1) * 16 + 20));
}

TEST(Scheduler, FullQueueRejectsWithRetryAfter) {
  Metrics metrics;
  SchedulerConfig cfg;
  cfg.max_queue = 3;
  cfg.max_active = 1;
  cfg.token_budget = 16;
  Scheduler s(engine(500.0), cfg, metrics);  // not started: nothing leaves the queue
  Collector c;
  auto sc = scene(2);
  for (int i = 1; i <= 3; ++i) EXPECT_EQ(s.submit(qa_job("a", i, sc, c)).status, SubmitStatus::accepted);
  const auto r = s.submit(qa_job("a", 4, sc, c));
  EXPECT_EQ(r.status, SubmitStatus::queue_full);
  EXPECT_EQ(r.retry_after_ms, cfg.retry_after_ms);
  EXPECT_NE(r.reason.find("batch queue is full (3/3)"), std::string::npos) << r.reason;
  // The interactive class has its own queue: a robot is not blocked by batch QA.
  EXPECT_EQ(s.submit(nav_job("s1", 1, c)).status, SubmitStatus::accepted);
  s.start();
  ASSERT_TRUE(c.wait_for(4));
  // Interactive first even though it was submitted last.
  EXPECT_EQ(c.done.front().first, "robot#1");
}

TEST(Scheduler, DeadlinesExpireQueuedAndRunningJobs) {
  Metrics metrics;
  SchedulerConfig cfg;
  cfg.max_active = 1;
  cfg.token_budget = 8;  // many small steps
  Scheduler s(engine(2000.0), cfg, metrics);
  s.start();
  Collector c;
  auto sc = scene(4);
  auto slow = qa_job("a", 1, sc, c);
  slow.deadline = Clock::now() + std::chrono::milliseconds(30);  // prefix alone takes ~200 ms
  auto queued = qa_job("a", 2, sc, c);
  queued.deadline = Clock::now() + std::chrono::milliseconds(10);
  s.submit(std::move(slow));
  s.submit(std::move(queued));
  ASSERT_TRUE(c.wait_for(2));
  EXPECT_EQ(c.find("a#1")->outcome, Outcome::expired);
  EXPECT_EQ(c.find("a#2")->outcome, Outcome::expired);
}

TEST(Scheduler, NewerActOfASessionSupersedesTheOlder) {
  Metrics metrics;
  SchedulerConfig cfg;
  Scheduler s(engine(200.0), cfg, metrics);
  Collector c;
  for (int i = 1; i <= 4; ++i) s.submit(nav_job("s1", i, c));
  s.start();
  ASSERT_TRUE(c.wait_for(4));
  for (int i = 1; i <= 3; ++i) EXPECT_EQ(c.find("robot#" + std::to_string(i))->outcome, Outcome::superseded);
  EXPECT_EQ(c.find("robot#4")->outcome, Outcome::ok);
  // A running one is superseded too (its prefill takes ~50 ms at 1 ms per token).
  s.reload([] { return engine(1000.0); }, [](const std::string&) {});
  while (s.stats().engine_generation == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  s.submit(nav_job("s1", 5, c));
  while (s.stats().active == 0) std::this_thread::sleep_for(std::chrono::microseconds(200));
  s.submit(nav_job("s1", 6, c));
  ASSERT_TRUE(c.wait_for(6));
  EXPECT_EQ(c.find("robot#5")->outcome, Outcome::superseded);
  EXPECT_EQ(c.find("robot#6")->outcome, Outcome::ok);
  // Issue 18: the per-session bookkeeping goes with the session's last job (it grew forever).
  for (int i = 0; i < 50; ++i) s.submit(nav_job("robot-" + std::to_string(i), 100 + i, c));
  ASSERT_TRUE(c.wait_for(56));
  EXPECT_EQ(s.stats().latest_only_keys, 0u);
}

TEST(Scheduler, CancelAnswersCancelledAndUnknownIsFalse) {
  Metrics metrics;
  SchedulerConfig cfg;
  Scheduler s(engine(), cfg, metrics);
  Collector c;
  auto sc = scene(2);
  s.submit(qa_job("a", 1, sc, c));
  EXPECT_TRUE(s.cancel({"a", 1}));
  EXPECT_FALSE(s.cancel({"a", 99}));
  ASSERT_TRUE(c.wait_for(1));
  EXPECT_EQ(c.find("a#1")->outcome, Outcome::cancelled);
}

TEST(Scheduler, ReloadSwapsTheEngineAndDropsCachedPrefixes) {
  Metrics metrics;
  SchedulerConfig cfg;
  Scheduler s(engine(), cfg, metrics);
  s.start();
  Collector c;
  auto sc = scene(3);
  s.submit(qa_job("a", 1, sc, c));
  ASSERT_TRUE(c.wait_for(1));
  std::mutex m;
  std::condition_variable cv;
  std::string err = "pending";
  s.reload(
      [] {
        test_support::TestEngineConfig tc;
        tc.checkpoint = "second";
        return test_support::make_test_engine(tc);
      },
      [&](const std::string& e) {
        std::lock_guard<std::mutex> lock(m);
        err = e;
        cv.notify_all();
      });
  {
    std::unique_lock<std::mutex> lock(m);
    ASSERT_TRUE(cv.wait_for(lock, std::chrono::seconds(10), [&] { return err != "pending"; }));
  }
  EXPECT_EQ(err, "");
  EXPECT_EQ(s.model().checkpoint, "second");
  s.submit(qa_job("a", 2, sc, c));
  ASSERT_TRUE(c.wait_for(2));
  EXPECT_EQ(s.stats().prefix_builds, 2u);  // the new weights need their own prefix KV
  // A factory that throws keeps the old engine.
  s.reload([]() -> std::unique_ptr<Engine> { throw std::runtime_error("no such checkpoint"); },
           [&](const std::string& e) {
             std::lock_guard<std::mutex> lock(m);
             err = e;
             cv.notify_all();
           });
  {
    std::unique_lock<std::mutex> lock(m);
    ASSERT_TRUE(cv.wait_for(lock, std::chrono::seconds(10), [&] { return err == "no such checkpoint"; }));
  }
  EXPECT_EQ(s.model().checkpoint, "second");
}

TEST(Scheduler, DrainFinishesWorkAndThenRefuses) {
  Metrics metrics;
  SchedulerConfig cfg;
  Scheduler s(engine(), cfg, metrics);
  s.start();
  Collector c;
  auto sc = scene(2);
  for (int i = 1; i <= 5; ++i) s.submit(qa_job("a", i, sc, c));
  s.drain();
  EXPECT_EQ(c.done.size(), 5u);
  for (auto& [k, r] : c.done) EXPECT_EQ(r.outcome, Outcome::ok) << k;
  EXPECT_EQ(s.submit(qa_job("a", 6, sc, c)).status, SubmitStatus::draining);
}

TEST(Scheduler, DrainIsBoundedByItsTimeoutAndStopAnswersTheRest) {
  Metrics metrics;
  SchedulerConfig cfg;
  Scheduler s(engine(20000.0), cfg, metrics);  // 20 ms per token: these jobs take seconds
  s.start();
  Collector c;
  auto sc = scene(2);
  for (int i = 1; i <= 5; ++i) s.submit(qa_job("a", i, sc, c));
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(s.drain(std::chrono::milliseconds(100)));
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(2));
  s.stop();
  ASSERT_TRUE(c.wait_for(5, std::chrono::seconds(5))) << "every job is answered, none dropped";
  int rejected = 0;
  for (auto& [k, r] : c.done) rejected += r.outcome == Outcome::rejected ? 1 : 0;
  EXPECT_GT(rejected, 0);
}

namespace {
bool has(const test_support::EngineCall& call, Task t) {
  return std::find(call.tasks.begin(), call.tasks.end(), t) != call.tasks.end();
}
// Six QA jobs running on a scene, then one robot step; returns the engine's call log.
std::vector<test_support::EngineCall> qa_then_robot(int batch_max_wait_ms, Collector& c) {
  Metrics metrics;
  SchedulerConfig cfg;
  cfg.model_threads = 2;
  cfg.batch_threads = 1;
  cfg.batch_max_wait_ms = batch_max_wait_ms;
  test_support::TestEngineConfig ec;
  ec.us_per_token = 50.0;
  ec.log = std::make_shared<test_support::EngineLog>();
  cfg.max_new_tokens = 200;
  Scheduler s(test_support::make_test_engine(ec), cfg, metrics);
  s.start();
  auto sc = scene(6);
  std::string long_question;  // the test engine answers "re: <question>", one word per step
  for (int w = 0; w < 100; ++w) long_question += " w" + std::to_string(w);
  for (int i = 1; i <= 6; ++i) {
    auto j = qa_job("a", i, sc, c);
    j.request.text += long_question;
    s.submit(std::move(j));
  }
  auto running = [&] {
    for (const auto& call : ec.log->snapshot())
      if (call.kind == "decode" && has(call, Task::qa)) return true;
    return false;
  };
  while (!running()) std::this_thread::sleep_for(std::chrono::microseconds(200));
  s.submit(nav_job("s1", 1, c));
  EXPECT_TRUE(c.wait_for(7));
  return ec.log->snapshot();
}
}  // namespace

TEST(Scheduler, BatchWorkSitsOutWhileARobotRunsAndUsesBatchThreadsAlone) {
  Collector c;
  const auto calls = qa_then_robot(/*batch_max_wait_ms=*/60000, c);
  for (auto& [k, r] : c.done) EXPECT_EQ(r.outcome, Outcome::ok) << k;
  std::size_t first = calls.size(), last = 0;
  for (std::size_t i = 0; i < calls.size(); ++i)
    if (has(calls[i], Task::nav)) {
      first = std::min(first, i);
      last = i;
    }
  ASSERT_LT(first, calls.size()) << "the robot's request never reached the engine";
  for (std::size_t i = first; i <= last; ++i)
    EXPECT_FALSE(has(calls[i], Task::qa)) << "call " << i << " (" << calls[i].kind << ") ran QA beside the robot";
  for (std::size_t i = 0; i < calls.size(); ++i) {
    if (has(calls[i], Task::nav)) EXPECT_EQ(calls[i].threads, 2) << "robot work on model_threads";
    else EXPECT_EQ(calls[i].threads, 1) << "call " << i << ": batch-only work on batch_threads";
  }
  // QA resumed after the robot was answered.
  EXPECT_TRUE(has(calls.back(), Task::qa) || last + 1 < calls.size());
}

TEST(Scheduler, BatchWorkThatWaitedItsMaximumRidesAlongWithTheRobot) {
  Collector c;
  const auto calls = qa_then_robot(/*batch_max_wait_ms=*/0, c);
  bool together = false;
  for (const auto& call : calls) together = together || (has(call, Task::nav) && has(call, Task::qa));
  EXPECT_TRUE(together) << "with batch_max_wait_ms = 0 QA decoding never waits for the robot";
}

TEST(Scheduler, BatchJobsLeaveOneSlotForARobot) {
  Metrics metrics;
  SchedulerConfig cfg;
  cfg.max_active = 2;
  test_support::TestEngineConfig ec;
  ec.us_per_token = 100.0;
  Scheduler s(test_support::make_test_engine(ec), cfg, metrics);
  Collector c;
  auto sc = scene(4);
  for (int i = 1; i <= 3; ++i) s.submit(qa_job("a", i, sc, c));
  s.submit(nav_job("s1", 1, c));
  s.start();
  ASSERT_TRUE(c.wait_for(4));
  // One QA job ran at a time beside the robot's slot, so the robot did not wait for QA a#2 and a#3.
  std::vector<std::string> order;
  for (auto& [k, r] : c.done) order.push_back(k);
  const auto pos = [&](const std::string& k) { return std::find(order.begin(), order.end(), k) - order.begin(); };
  EXPECT_LT(pos("robot#1"), pos("a#2"));
  EXPECT_LT(pos("robot#1"), pos("a#3"));
}

TEST(SchedulerConfig, ValidateNamesTheField) {
  SchedulerConfig cfg;
  cfg.token_budget = 4;
  cfg.max_active = 8;
  try {
    cfg.validate();
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("scheduler.token_budget"), std::string::npos);
  }
}

TEST(Metrics, PrometheusTextHasTypesBucketsAndCounts) {
  Metrics m;
  m.add("insightmap_requests_total", "task=\"qa\",outcome=\"ok\"", 3);
  m.observe("insightmap_stage_seconds", "stage=\"prefill\"", 0.003);
  m.observe("insightmap_stage_seconds", "stage=\"prefill\"", 0.2);
  m.set("insightmap_sessions", "", 2);
  const auto text = m.prometheus_text();
  EXPECT_NE(text.find("# TYPE insightmap_requests_total counter\n"), std::string::npos);
  EXPECT_NE(text.find("insightmap_requests_total{task=\"qa\",outcome=\"ok\"} 3\n"), std::string::npos);
  EXPECT_NE(text.find("# TYPE insightmap_stage_seconds histogram\n"), std::string::npos);
  EXPECT_NE(text.find("insightmap_stage_seconds_bucket{stage=\"prefill\",le=\"0.005\"} 1\n"), std::string::npos);
  EXPECT_NE(text.find("insightmap_stage_seconds_bucket{stage=\"prefill\",le=\"+Inf\"} 2\n"), std::string::npos);
  EXPECT_NE(text.find("insightmap_stage_seconds_count{stage=\"prefill\"} 2\n"), std::string::npos);
  EXPECT_NE(text.find("insightmap_sessions 2\n"), std::string::npos);
}

TEST(ServerConfig, DefaultFileLoadsAndUnknownKeysAreErrors) {
  const auto c = ServerConfig::load(std::string(INSIGHTMAP_SOURCE_DIR) + "/configs/server/default.json");
  EXPECT_NO_THROW(c.validate());
  EXPECT_EQ(c.scheduler.max_queue, 64u);
  EXPECT_EQ(ServerConfig::from_json(c.to_json()).to_json(), c.to_json());  // round trip
  try {
    ServerConfig::from_json({{"scheduler", {{"max_qeue", 3}}}});
    FAIL() << "a typo must not fall back to the default";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("scheduler.max_qeue"), std::string::npos) << e.what();
  }
  ServerConfig bad;
  bad.qos = "carrier-pigeon";
  EXPECT_THROW(bad.validate(), std::invalid_argument);
  EXPECT_EQ(c.decode_weights, "f32");
  EXPECT_EQ(ServerConfig::from_json({{"decode_weights", "bf16"}}).decode_weights, "bf16");
  ServerConfig fp8;
  fp8.decode_weights = "fp8";
  try {
    fp8.validate();
    FAIL() << "decode_weights fp8 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'fp8'"), std::string::npos) << e.what();
  }
}

// A trained checkpoint's corpus.json decides the session/scene inputs (what the model was trained
// on); a checkpoint without one keeps the config; a broken one is an error naming the file.
TEST(ServerConfig, CheckpointCorpusSettingsReplaceTheSessionInputs) {
  const auto dir = std::filesystem::temp_directory_path() / ("im-ckpt-corpus-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  ServerConfig c;
  c.checkpoint = dir.string();
  EXPECT_TRUE(apply_checkpoint_corpus(c).empty());
  {
    std::ofstream out(dir / "corpus.json");
    out << R"({"nav": {"view_px": 28, "map_px": 64, "max_history_views": 4, "map_variant": "unnumbered"},
               "static": {"view_px": 24}})";
  }
  const auto changed = apply_checkpoint_corpus(c);
  EXPECT_EQ(c.session.view_px, 28);
  EXPECT_EQ(c.session.max_history_views, 4u);
  EXPECT_EQ(c.session.map_variant, insightmap::tasks::MapVariant::unnumbered);
  EXPECT_EQ(c.scene.view_px, 24);
  EXPECT_NE(std::find(changed.begin(), changed.end(), "session.view_px=28"), changed.end());
  EXPECT_NE(std::find(changed.begin(), changed.end(), "session.map_variant=unnumbered"), changed.end());
  EXPECT_EQ(ServerConfig::from_json(c.to_json()).session.map_variant, insightmap::tasks::MapVariant::unnumbered);
  {
    std::ofstream out(dir / "corpus.json");
    out << R"({"nav": {"view_px": 1}})";
  }
  try {
    apply_checkpoint_corpus(c);
    FAIL() << "an invalid recorded value must be an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("corpus.json"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}
