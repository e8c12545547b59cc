#include "insightmap/clients/robot.hpp"

#include "insightmap/clients/stats.hpp"
#include "insightmap/data/corpus.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/tasks/actions.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <thread>

namespace insightmap::clients {

using Clock = std::chrono::steady_clock;

namespace {
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }
int share(int total, int parts, int i) { return total / parts + (i < total % parts ? 1 : 0); }
}  // namespace

FrameEncoding parse_frame_encoding(const std::string& name) {
  if (name == "raw") return FrameEncoding::raw;
  if (name == "png") return FrameEncoding::png;
  if (name == "jpeg" || name == "jpg") return FrameEncoding::jpeg;
  throw std::invalid_argument("encoding: unknown '" + name + "' (raw, png, jpeg)");
}

const char* frame_encoding_name(FrameEncoding e) {
  switch (e) {
    case FrameEncoding::raw: return "raw";
    case FrameEncoding::png: return "png";
    case FrameEncoding::jpeg: return "jpeg";
  }
  return "?";
}

void RobotConfig::validate() const {
  bench.validate();
  if (width < 16 || width > 1024) throw std::invalid_argument("width: " + std::to_string(width) + " not in 16-1024");
  if (height < 16 || height > 1024) throw std::invalid_argument("height: " + std::to_string(height) + " not in 16-1024");
  if (!(rate_hz >= 0.0)) throw std::invalid_argument("rate: must be >= 0 Hz");
  if (!(odometry_noise_m >= 0.0 && odometry_noise_m < 10.0))
    throw std::invalid_argument("odometry-noise: " + std::to_string(odometry_noise_m) + " not in [0, 10) m");
  if (resume_attempts < 0) throw std::invalid_argument("resume_attempts: must be >= 0");
}

RemoteNavPolicy::RemoteNavPolicy(Client& client, const RobotConfig& config)
    : client_(client), config_(config), noise_rng_(config.noise_seed) {
  config_.validate();
}

void RemoteNavPolicy::begin_episode(const eval::BenchScene& scene, const data::NavEpisode& episode, std::uint64_t) {
  const auto k = spatial::CameraIntrinsics::from_hfov(config_.width, config_.height, scene.sim->config().hfov_deg);
  intrinsics_.width(static_cast<std::uint32_t>(k.width));
  intrinsics_.height(static_cast<std::uint32_t>(k.height));
  intrinsics_.fx(k.fx);
  intrinsics_.fy(k.fy);
  intrinsics_.cx(k.cx);
  intrinsics_.cy(k.cy);
  instruction_ = episode.episode.instruction_text;
  drift_.setZero();
  session_ = client_.open_session(instruction_, intrinsics_).session_id();
}

void RemoteNavPolicy::end_episode() {
  if (session_.empty()) return;
  try {
    client_.close_session(session_);
  } catch (const std::exception&) {
    // The session expires on the server anyway; the episode's result does not depend on it.
  }
  session_.clear();
}

wire::Reply RemoteNavPolicy::step_once(const wire::RgbdFrame& frame, std::uint32_t step, StepSample& s) {
  wire::Request req = make_request(wire::REQ_OBSERVE_ACT);
  req.observe().session_id(session_);
  req.observe().frame(frame);
  CallOptions co;
  co.frames_topic = true;
  co.throw_on_error = false;
  CallStats st;
  wire::Reply r = client_.call(req, co, &st);
  s.round_trip_ms = st.round_trip_ms;
  s.attempts = st.attempts;
  // A resent observe_act whose first copy was fused is refused as a repeated step (the server
  // does not deduplicate ids): the frame is in the memory, so ask for the action alone.
  if (r.error() == wire::INVALID_ARGUMENT && st.attempts > 1 && r.error_field().find("step") != std::string::npos) {
    const auto t0 = Clock::now();
    client_.act(session_, step, &r);
    s.round_trip_ms += ms_since(t0);
  }
  if (r.error() != wire::OK) throw ServerError(r.error(), r.error_field(), "observe_act: " + describe_error(r));
  return r;
}

eval::NavDecision RemoteNavPolicy::act(const eval::NavStepInput& in) {
  if (config_.rate_hz > 0 && last_step_ != Clock::time_point{}) {
    const auto period = std::chrono::duration<double>(1.0 / config_.rate_hz);
    std::this_thread::sleep_until(last_step_ + std::chrono::duration_cast<Clock::duration>(period));
  }
  last_step_ = Clock::now();
  StepSample s;
  const spatial::Simulator& sim = *in.scene->sim;
  const auto t_render = Clock::now();
  spatial::CameraIntrinsics k;
  k.width = static_cast<int>(intrinsics_.width());
  k.height = static_cast<int>(intrinsics_.height());
  k.fx = intrinsics_.fx(), k.fy = intrinsics_.fy(), k.cx = intrinsics_.cx(), k.cy = intrinsics_.cy();
  const Eigen::Isometry3f T = sim.T_world_cam();
  const spatial::RgbdFrame obs = sim.renderer().render_one(T, k);
  s.render_ms = ms_since(t_render);

  const auto t_enc = Clock::now();
  wire::RgbdFrame f;
  const auto step = static_cast<std::uint32_t>(in.macro_step);
  f.step(step);
  switch (config_.encoding) {
    case FrameEncoding::raw:
      f.rgb(protocol::encode_rgb(obs.rgb, wire::ENC_RAW_RGB8));
      f.depth(protocol::encode_depth(obs.depth, wire::ENC_RAW_DEPTH_F32));
      break;
    case FrameEncoding::png:
      f.rgb(protocol::encode_rgb(obs.rgb, wire::ENC_PNG));
      f.depth(protocol::encode_depth(obs.depth, wire::ENC_PNG));
      break;
    case FrameEncoding::jpeg:
      f.rgb(protocol::encode_rgb(obs.rgb, wire::ENC_JPEG));
      f.depth(protocol::encode_depth(obs.depth, wire::ENC_PNG));
      break;
  }
  // Odometry: the true pose plus an accumulated random walk in the floor plane (what wheel
  // odometry drifts by); the simulator, and so the metrics, keep the true pose.
  Eigen::Isometry3f T_sent = T;
  if (config_.odometry_noise_m > 0 && in.macro_step > 0) {
    std::normal_distribution<float> n(0.0f, static_cast<float>(config_.odometry_noise_m));
    drift_ += Eigen::Vector3f(n(noise_rng_), n(noise_rng_), 0.0f);
  }
  T_sent.translation() += drift_;
  f.T_world_cam(protocol::pose_to_wire(T_sent));
  f.timestamp_ns(static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                                std::chrono::system_clock::now().time_since_epoch())
                                                .count()));
  s.encode_ms = ms_since(t_enc);
  s.request_bytes = f.rgb().data().size() + f.depth().data().size();

  wire::Reply r;
  for (int attempt = 0;; ++attempt) {
    try {
      r = step_once(f, step, s);
      break;
    } catch (const TimeoutError&) {
      if (attempt >= config_.resume_attempts) throw;
      // Lost contact: new participant, same client id, re-attach to the session; a server that
      // restarted meanwhile has no such session (NOT_FOUND "server restarted"), so the episode
      // goes on in a new one (its spatial memory starts again from this frame).
      client_.reconnect();
      try {
        session_ = client_.open_session(instruction_, intrinsics_, {}, session_).session_id();
      } catch (const ServerError& e) {
        if (e.code != wire::NOT_FOUND) throw;
        session_ = client_.open_session(instruction_, intrinsics_, {}).session_id();
      }
    }
  }
  s.server = r.timings();
  samples_.push_back(s);

  eval::NavDecision d;
  d.text = r.act().action_text();
  d.ms = s.round_trip_ms;
  d.context_tokens = static_cast<int>(r.timings().prefill_tokens());
  const tasks::ActionParse p = tasks::parse_macro_action(d.text, tasks::macro_config_for(sim.config()));
  d.parse_ok = p.ok;
  d.parse_note = p.ok ? p.note : p.reason;
  d.action = p.ok ? p.action : tasks::MacroAction{spatial::Action::stop, 1};
  return d;
}

std::vector<std::string> apply_checkpoint_nav_settings(const std::string& dir, eval::HarnessConfig& bench) {
  // The same reader insightmap-eval and insightmapd use (data::apply_corpus_settings).
  const nlohmann::json corpus = data::read_checkpoint_corpus(dir);
  try {
    return data::apply_corpus_settings(corpus, bench.nav, bench.statics);
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(dir + "/" + data::kCheckpointCorpusFile + ": " + e.what());
  }
}

std::vector<eval::BenchScene> make_robot_scenes(const eval::HarnessConfig& bench) {
  bench.validate();
  const std::vector<std::uint64_t> seeds =
      bench.scene_seeds.empty() ? spatial::scene_seeds_for_split(spatial::parse_split(bench.split), bench.scenes)
                                : bench.scene_seeds;
  std::vector<eval::BenchScene> out;
  const int k = static_cast<int>(seeds.size());
  for (int i = 0; i < k; ++i) {
    const int n = share(bench.episodes, k, i);
    if (n == 0) continue;
    out.push_back(eval::make_bench_scene(seeds[static_cast<std::size_t>(i)], n, 0, bench));
  }
  return out;
}

RobotRun run_episodes(std::vector<eval::BenchScene>& scenes, eval::NavPolicy& policy, const eval::HarnessConfig& bench,
                      const std::function<void(const std::string&)>& progress) {
  const auto t0 = Clock::now();
  RobotRun run;
  std::vector<eval::NavMetrics> per;
  auto* remote = dynamic_cast<RemoteNavPolicy*>(&policy);
  for (auto& bs : scenes)
    for (const auto& ep : bs.episodes) {
      eval::EpisodeRecord rec;
      try {
        rec = eval::run_nav_episode(bs, ep, ep.episode.instruction_text, policy, bench, false, bench.seed);
      } catch (...) {
        if (remote) remote->end_episode();
        throw;
      }
      if (remote) remote->end_episode();
      per.push_back(rec.metrics);
      if (progress)
        progress("episode " + rec.episode_id + ": " + std::to_string(rec.macro_steps) + " macro steps, " +
                 format_nav_metrics(rec.metrics));
      run.episodes.push_back(std::move(rec));
    }
  if (per.empty()) throw std::invalid_argument("episodes: no episodes to run (give --episodes >= 1)");
  run.mean = eval::mean_metrics(per);
  if (remote) run.steps = remote->samples();
  run.seconds = ms_since(t0) / 1000.0;
  return run;
}

RobotRun run_robot(Client& client, const RobotConfig& config, const std::function<void(const std::string&)>& progress) {
  config.validate();
  if (!client.connected()) client.connect();
  auto scenes = make_robot_scenes(config.bench);
  RemoteNavPolicy policy(client, config);
  return run_episodes(scenes, policy, config.bench, progress);
}

std::string format_nav_metrics(const eval::NavMetrics& m) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "NE %.3f  OS %.3f  SR %.3f  SPL %.3f  nDTW %.3f  SDTW %.3f  TL %.3f  steps %.1f",
                m.ne, m.os, m.sr, m.spl, m.ndtw, m.sdtw, m.tl, m.steps);
  return buf;
}

cv::Mat trajectory_png_image(const eval::BenchScene& scene, const eval::EpisodeRecord& e, int px_per_m) {
  const spatial::NavGrid& g = scene.sim->navgrid();
  const float m_per_px = 1.0f / static_cast<float>(px_per_m);
  const float W = static_cast<float>(g.width()) * g.cell_size(), H = static_cast<float>(g.height()) * g.cell_size();
  const int w = std::max(1, static_cast<int>(W * px_per_m)), h = std::max(1, static_cast<int>(H * px_per_m));
  if (static_cast<long>(w) * h > (1L << 24)) throw std::invalid_argument("trajectory figure too large");
  cv::Mat img(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      // Row 0 is the top: world y grows upwards in the figure.
      const Eigen::Vector2f p = g.origin() + Eigen::Vector2f((static_cast<float>(x) + 0.5f) * m_per_px,
                                                             (static_cast<float>(h - 1 - y) + 0.5f) * m_per_px);
      img.at<cv::Vec3b>(y, x) = g.navigable_at(p) ? cv::Vec3b(235, 235, 235) : cv::Vec3b(70, 70, 70);
    }
  auto px = [&](double wx, double wy) {
    return cv::Point(static_cast<int>((wx - g.origin().x()) * px_per_m),
                     h - 1 - static_cast<int>((wy - g.origin().y()) * px_per_m));
  };
  std::vector<cv::Point> ref, path;
  for (const auto& p : e.trace.gt_locations) ref.push_back(px(p.x, p.y));
  for (const auto& p : e.trace.positions) path.push_back(px(p.x, p.y));
  if (ref.size() > 1) cv::polylines(img, ref, false, cv::Scalar(40, 170, 40), 2, cv::LINE_AA);  // RGB order
  if (path.size() > 1) cv::polylines(img, path, false, cv::Scalar(30, 80, 220), 2, cv::LINE_AA);
  if (!path.empty()) cv::circle(img, path.front(), 6, cv::Scalar(30, 80, 220), 2, cv::LINE_AA);
  const cv::Point goal = px(e.trace.goal.x, e.trace.goal.y);
  cv::drawMarker(img, goal, cv::Scalar(220, 40, 40), cv::MARKER_CROSS, 14, 3);
  cv::putText(img, e.episode_id, cv::Point(6, 16), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
  cv::putText(img, format_nav_metrics(e.metrics).substr(0, 60), cv::Point(6, h - 8), cv::FONT_HERSHEY_SIMPLEX, 0.38,
              cv::Scalar(0, 0, 0), 1);
  return img;
}

void write_trajectory_png(const eval::BenchScene& scene, const eval::EpisodeRecord& e, const std::string& path) {
  cv::Mat rgb = trajectory_png_image(scene, e), bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<uchar> png;
  if (!cv::imencode(".png", bgr, png)) throw std::runtime_error("cannot encode the trajectory figure");
  write_file_atomic(path, std::string(png.begin(), png.end()));
}

}  // namespace insightmap::clients
