// A simulated robot driven closed loop by insightmapd (insightmap-robot, docs/clients.md).
//
// The episodes are exactly those insightmap-eval evaluates for the same --split / --scenes /
// --scene-seeds / --episodes / --seed: the scenes and their episodes come from
// eval::make_bench_scene with the same HarnessConfig and the same per-scene share of episodes, and
// every episode runs through eval::run_nav_episode, so the low-level execution of macro-actions
// (tasks' macro grammar, collisions, the 500-step limit), the recorded trajectory, the geodesic
// distances and the metrics (eval/nav.hpp) are computed by the same code. Only the policy differs:
// RemoteNavPolicy renders RGB-D at the robot's own resolution, sends it with the (optionally
// noisy) odometry pose to the server in one observe_act request and parses the reply's
// action_text with tasks::parse_macro_action (unparseable -> STOP, as the in-process model
// policy does).
#pragma once

#include "insightmap/clients/client.hpp"
#include "insightmap/eval/harness.hpp"

#include <functional>
#include <random>
#include <string>
#include <vector>

namespace insightmap::clients {

// raw: RGB8 + float32 depth; png: PNG RGB + 16-bit PNG depth (mm); jpeg: JPEG RGB + 16-bit PNG depth.
enum class FrameEncoding { raw, png, jpeg };
FrameEncoding parse_frame_encoding(const std::string& name);  // throws naming the value and the choices
const char* frame_encoding_name(FrameEncoding e);

struct RobotConfig {
  eval::HarnessConfig bench;        // split / scene_seeds / scenes / episodes / seed / max_low_steps
  FrameEncoding encoding = FrameEncoding::jpeg;
  int width = 128, height = 128;    // rendered and sent frame size, pixels
  double rate_hz = 0.0;             // max macro steps per second (0 = as fast as replies come)
  double odometry_noise_m = 0.0;    // std-dev (metres) of the per-step random walk added to the sent position
  std::uint64_t noise_seed = 1;
  int resume_attempts = 1;          // reconnect + resume per step after a timeout
  void validate() const;            // throws std::invalid_argument naming the field
};

// Client-side record of one navigation step.
struct StepSample {
  double round_trip_ms = 0;         // observe_act write -> reply
  double render_ms = 0, encode_ms = 0;
  std::size_t request_bytes = 0;    // RGB + depth payload bytes
  wire::StageTimings server;        // the server's per-stage timings
  int attempts = 1;
};

// The navigation policy of the server, as a harness policy.
class RemoteNavPolicy : public eval::NavPolicy {
 public:
  RemoteNavPolicy(Client& client, const RobotConfig& config);
  std::string name() const override { return "server"; }
  void begin_episode(const eval::BenchScene& scene, const data::NavEpisode& episode, std::uint64_t seed) override;
  eval::NavDecision act(const eval::NavStepInput& in) override;
  void end_episode();  // closes the session (errors ignored: the episode is over)
  const std::vector<StepSample>& samples() const { return samples_; }
  const std::string& session_id() const { return session_; }

 private:
  wire::Reply step_once(const wire::RgbdFrame& frame, std::uint32_t step, StepSample& s);
  Client& client_;
  RobotConfig config_;
  std::string session_, instruction_;
  wire::CameraIntrinsics intrinsics_;
  std::mt19937_64 noise_rng_;
  Eigen::Vector3f drift_ = Eigen::Vector3f::Zero();
  std::vector<StepSample> samples_;
  std::chrono::steady_clock::time_point last_step_{};
};

// insightmap-eval draws its episodes with the corpus settings the checkpoint was trained on (its
// corpus.json, eval::apply_checkpoint_settings). This applies the same settings to `bench.nav` /
// `bench.statics` through data::apply_corpus_settings without loading weights, so the robot draws
// the same episodes. A missing corpus.json applies nothing. Returns the keys applied; throws
// std::runtime_error naming the file when it is not valid JSON or holds a bad value.
std::vector<std::string> apply_checkpoint_nav_settings(const std::string& checkpoint_dir, eval::HarnessConfig& bench);

// The benchmark scenes (with their navigation episodes) of `config.bench`, as insightmap-eval draws them.
std::vector<eval::BenchScene> make_robot_scenes(const eval::HarnessConfig& bench);

struct RobotRun {
  std::vector<eval::EpisodeRecord> episodes;
  eval::NavMetrics mean;
  std::vector<StepSample> steps;
  double seconds = 0;
};
// Runs every episode of `scenes` through `policy` (RemoteNavPolicy for the robot; tests pass an
// in-process policy) and averages the metrics. progress (may be null): one line per episode.
RobotRun run_episodes(std::vector<eval::BenchScene>& scenes, eval::NavPolicy& policy, const eval::HarnessConfig& bench,
                      const std::function<void(const std::string&)>& progress = nullptr);
RobotRun run_robot(Client& client, const RobotConfig& config,
                   const std::function<void(const std::string&)>& progress = nullptr);

// Top-down view of the scene's navigation grid (free space light, obstacles dark) with the
// episode's reference path (green), the driven path (blue), start (circle) and goal (cross).
cv::Mat trajectory_png_image(const eval::BenchScene& scene, const eval::EpisodeRecord& episode, int px_per_m = 40);
void write_trajectory_png(const eval::BenchScene& scene, const eval::EpisodeRecord& episode, const std::string& path);

// "NE 1.23  OS 0.50 ..." one line of the headline measures.
std::string format_nav_metrics(const eval::NavMetrics& m);

}  // namespace insightmap::clients
