// The simulated robot through a real server equals the same episodes computed in-process.
//
// The server under test runs the deterministic test engine, whose navigation reply at frame step t
// is "turn left 30 degrees" when t % 4 == 3 and "move forward 50 cm" otherwise
// (tests/server/test_engine.cpp). The in-process run gives the harness that very policy, so every
// difference between the two would come from the robot's path through DDS: frames, steps,
// action parsing, macro expansion, the trajectory or the metrics.
#include "insightmap/clients/robot.hpp"
#include "robot_support.hpp"
#include "support.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <filesystem>

namespace ic = insightmap::clients;
namespace ie = insightmap::eval;

namespace {

class TestEngineRule : public ie::NavPolicy {
 public:
  std::string name() const override { return "in-process"; }
  void begin_episode(const ie::BenchScene&, const insightmap::data::NavEpisode&, std::uint64_t) override {}
  ie::NavDecision act(const ie::NavStepInput& in) override {
    ie::NavDecision d;
    d.text = in.macro_step % 4 == 3 ? "turn left 30 degrees" : "move forward 50 cm";
    const auto p = insightmap::tasks::parse_macro_action(d.text, insightmap::tasks::macro_config_for(in.scene->sim->config()));
    d.action = p.action;
    d.parse_ok = p.ok;
    return d;
  }
};

}  // namespace

TEST(Robot, ClosedLoopThroughTheServerEqualsInProcess) {
  auto server = ic::test_support::start_server(131);
  ic::ClientOptions co;
  co.domain = 131;
  co.name = "robot-test";
  co.timeout = std::chrono::milliseconds(10000);
  ic::Client client(co);
  ic::test_support::wait_ready(client, *server);

  const ic::RobotConfig cfg = ic::test_support::small_robot_config(ic::FrameEncoding::png);
  const ic::RobotRun remote = ic::run_robot(client, cfg);
  auto scenes = ic::make_robot_scenes(cfg.bench);
  TestEngineRule rule;
  const ic::RobotRun local = ic::run_episodes(scenes, rule, cfg.bench);

  ASSERT_EQ(remote.episodes.size(), 2u);
  ASSERT_EQ(local.episodes.size(), 2u);
  std::size_t steps = 0;
  for (std::size_t i = 0; i < 2; ++i) {
    const auto& a = remote.episodes[i];
    const auto& b = local.episodes[i];
    EXPECT_EQ(a.episode_id, b.episode_id);
    EXPECT_EQ(a.macro_steps, b.macro_steps);
    EXPECT_EQ(a.parse_failures, 0);
    ASSERT_EQ(a.trace.positions.size(), b.trace.positions.size());
    EXPECT_GT(a.trace.positions.size(), 10u);  // it moved: 40 low-level steps at most
    for (std::size_t t = 0; t < a.trace.positions.size(); ++t) EXPECT_EQ(a.trace.positions[t], b.trace.positions[t]) << t;
    EXPECT_EQ(a.metrics.ne, b.metrics.ne);
    EXPECT_EQ(a.metrics.spl, b.metrics.spl);
    EXPECT_EQ(a.metrics.ndtw, b.metrics.ndtw);
    EXPECT_EQ(a.metrics.tl, b.metrics.tl);
    steps += static_cast<std::size_t>(a.macro_steps);
  }
  EXPECT_EQ(remote.mean.ne, local.mean.ne);
  EXPECT_EQ(remote.mean.sr, local.mean.sr);
  EXPECT_EQ(remote.mean.ndtw, local.mean.ndtw);
  // One observe_act per macro step, each with the server's timings.
  ASSERT_EQ(remote.steps.size(), steps);
  for (const auto& s : remote.steps) {
    EXPECT_GT(s.server.total_ms(), 0.0f);
    EXPECT_GE(s.round_trip_ms, s.server.total_ms());
  }

  // The CLI prints the same mean metrics and writes the trajectory figure.
  const std::string png = (std::filesystem::temp_directory_path() / "insightmap_robot_test.png").string();
  std::filesystem::remove(png);
  const auto r = ic::test_support::run_command(
      std::string(INSIGHTMAP_BIN_DIR) +
      "/insightmap-robot --domain 131 --split val_unseen --scenes 1 --episodes 2 --max-low-steps 40 --width 64"
      " --height 64 --encoding jpeg --trajectory-png " + png);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("metrics: " + ic::format_nav_metrics(local.mean)), std::string::npos) << r.output;
  const cv::Mat fig = cv::imread(png);
  EXPECT_FALSE(fig.empty());
  EXPECT_GT(fig.cols, 100);
  EXPECT_EQ(server->stop(), 0);
}

TEST(Robot, BadEncodingIsAOneLineError) {
  const auto r = ic::test_support::run_command(std::string(INSIGHTMAP_BIN_DIR) + "/insightmap-robot --encoding bmp");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.output.find("encoding: unknown 'bmp'"), std::string::npos) << r.output;
}
