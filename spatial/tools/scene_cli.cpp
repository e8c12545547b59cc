// insightmap-scene: look at a generated (or ScanNet) scene. Writes a top-down overview, first-person
// RGB/depth views chosen by greedy coverage, an expert episode's rendered frames, and the scene
// as PLY + JSON; --bench prints renderer and simulator throughput.
#include "insightmap/spatial/episode.hpp"
#include "insightmap/spatial/expert.hpp"
#include "insightmap/spatial/map_render.hpp"
#include "insightmap/spatial/ply.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/spatial/renderer.hpp"
#include "insightmap/spatial/simulator.hpp"
#include "insightmap/spatial/tsdf.hpp"
#include "insightmap/spatial/view_selection.hpp"

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <numeric>
#include <random>
#include <sstream>
#include <thread>

#include <time.h>

namespace sp = insightmap::spatial;
namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }
// CPU time of the whole process (all threads), ms: on a shared machine wall time includes the
// time other processes hold the cores, CPU time does not.
double cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

void write_png(const fs::path& p, const cv::Mat& bgr) {
  const fs::path tmp = p.string() + ".tmp.png";
  if (!cv::imwrite(tmp.string(), bgr)) throw std::runtime_error("cannot write '" + p.string() + "'");
  fs::rename(tmp, p);
}

cv::Mat rgb_to_bgr(const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

// Depth as a colour map over [0, max_m]; pixels without a hit are black.
cv::Mat depth_to_bgr(const cv::Mat& depth, float max_m) {
  cv::Mat d8;
  depth.convertTo(d8, CV_8U, 255.0 / max_m);
  cv::Mat out;
  cv::applyColorMap(d8, out, cv::COLORMAP_TURBO);
  out.setTo(cv::Scalar(0, 0, 0), depth <= 0.0f);
  return out;
}

// Own top-down rasterisation: triangles (no ceiling) painted bottom-up in their vertex colours,
// then room names, object labels, optional numbered camera locations and a path.
struct Overview {
  float ppm;
  Eigen::Vector2f lo;
  int w, h;
  cv::Point px(const Eigen::Vector2f& p) const {
    return {static_cast<int>(std::lround((p.x() - lo.x()) * ppm)), static_cast<int>(std::lround(h - 1 - (p.y() - lo.y()) * ppm))};
  }
};

cv::Mat overview(const sp::Scene& scene, const sp::RayCaster& caster, float ppm, Overview& ov) {
  const auto b = scene.bounds();
  ov.ppm = ppm;
  ov.lo = b.min().head<2>() - Eigen::Vector2f(0.3f, 0.3f);
  ov.w = static_cast<int>(std::ceil((b.max().x() - b.min().x() + 0.6f) * ppm));
  ov.h = static_cast<int>(std::ceil((b.max().y() - b.min().y() + 0.6f) * ppm));
  cv::Mat img(ov.h, ov.w, CV_8UC3, cv::Scalar(255, 255, 255));
  const float ceiling = scene.floors.empty() ? b.max().z() : scene.floors[0].z + scene.floors[0].height;
  std::vector<std::pair<float, std::size_t>> order;
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
    const auto& tri = scene.triangles[t];
    const Eigen::Vector3f a = scene.vertices[tri[0]], bb = scene.vertices[tri[1]], c = scene.vertices[tri[2]];
    const Eigen::Vector3f n = (bb - a).cross(c - a);
    if (n.z() < 0 && std::max({a.z(), bb.z(), c.z()}) >= ceiling - 0.05f) continue;  // ceiling
    // Structure hanging above head height (door lintels) would hide the doorways: a downward ray
    // from just inside its top stops on the lintel's underside instead of reaching the floor.
    if (scene.face_instance[t] == 0 && std::min({a.z(), bb.z(), c.z()}) > 1.8f) {
      if (n.z() <= 0.5f * n.norm()) continue;  // sides of a lintel (walls' sides start at the floor)
      const Eigen::Vector3f m = (a + bb + c) / 3.0f - Eigen::Vector3f(0, 0, 0.01f);
      const auto hit = caster.first_hit(m, {0, 0, -1});
      if (hit && hit->point_world.z() > 1.5f) continue;
    }
    order.emplace_back(std::max({a.z(), bb.z(), c.z()}), t);
  }
  std::sort(order.begin(), order.end());
  for (const auto& [z, t] : order) {
    const auto& tri = scene.triangles[t];
    cv::Point pts[3];
    int rgb[3] = {0, 0, 0};
    for (int k = 0; k < 3; ++k) {
      pts[k] = ov.px(scene.vertices[tri[k]].head<2>());
      for (int ch = 0; ch < 3; ++ch) rgb[ch] += scene.colours[tri[k]][ch];
    }
    cv::Scalar col(rgb[2] / 3, rgb[1] / 3, rgb[0] / 3);
    if (scene.face_instance[t] == 0 && z > 0.5f) col = cv::Scalar(60, 60, 60);  // walls dark
    cv::fillConvexPoly(img, pts, 3, col, cv::LINE_AA);
  }
  for (const auto& r : scene.rooms) {
    const Eigen::Vector2f c = 0.5f * (r.box_min + r.box_max);
    const cv::Point p = ov.px(c) + cv::Point(-static_cast<int>(r.type.size()) * 4, -static_cast<int>(0.3f * (r.box_max.y() - r.box_min.y()) * ppm));
    cv::putText(img, r.type, p, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 3, cv::LINE_AA);
    cv::putText(img, r.type, p, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(20, 20, 20), 1, cv::LINE_AA);
  }
  for (const auto& o : scene.objects) {
    const cv::Point a = ov.px(o.box_min.head<2>()), bb = ov.px(o.box_max.head<2>());
    cv::rectangle(img, cv::Rect(cv::Point(std::min(a.x, bb.x), std::min(a.y, bb.y)), cv::Point(std::max(a.x, bb.x), std::max(a.y, bb.y))),
                  cv::Scalar(0, 0, 0), 1);
    const std::string label = std::to_string(o.id) + " " + o.category;
    const cv::Point p = ov.px(0.5f * (o.box_min.head<2>() + o.box_max.head<2>())) + cv::Point(-12, 4);
    cv::putText(img, label, p, cv::FONT_HERSHEY_SIMPLEX, 0.32, cv::Scalar(255, 255, 255), 3, cv::LINE_AA);
    cv::putText(img, label, p, cv::FONT_HERSHEY_SIMPLEX, 0.32, cv::Scalar(0, 0, 160), 1, cv::LINE_AA);
  }
  return img;
}

cv::Mat montage(const std::vector<cv::Mat>& tiles, int cols) {
  if (tiles.empty()) return {};
  const int th = tiles[0].rows, tw = tiles[0].cols;
  const int rows = (static_cast<int>(tiles.size()) + cols - 1) / cols;
  cv::Mat out(rows * th, cols * tw, CV_8UC3, cv::Scalar(255, 255, 255));
  for (std::size_t i = 0; i < tiles.size(); ++i) {
    tiles[i].copyTo(out(cv::Rect(static_cast<int>(i % cols) * tw, static_cast<int>(i / cols) * th, tw, th)));
  }
  return out;
}

struct Stats { double median, min, max; };
Stats stats(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return {v[v.size() / 2], v.front(), v.back()};
}

int run_bench(const sp::Scene& scene, int reps, bool json) {
  sp::NavGrid grid(scene);
  sp::CandidateConfig cc;
  cc.spacing = 0.5f;
  const auto cands = sp::candidate_views(grid, cc);
  if (cands.empty()) throw std::runtime_error("bench: scene has no candidate views");
  std::mt19937_64 rng(7);
  nlohmann::json out = {{"scene", scene.id}, {"triangles", scene.num_triangles()},
                        {"threads", std::thread::hardware_concurrency()}, {"commit", INSIGHTMAP_SIM_COMMIT},
                        {"build", INSIGHTMAP_SIM_BUILD}};
  std::printf("commit %s, build: %s\n", INSIGHTMAP_SIM_COMMIT, INSIGHTMAP_SIM_BUILD);
  std::printf("scene %s: %zu triangles, %u hardware threads, %d repetitions (median [min, max])\n", scene.id.c_str(),
              scene.num_triangles(), std::thread::hardware_concurrency(), reps);
  for (int threads : {1, 0}) {
    sp::RendererConfig rc;
    rc.threads = threads;
    sp::Renderer renderer(scene, rc);
    for (int size : {128, 384}) {
      const int frames = size == 128 ? 64 : 8;
      std::vector<Eigen::Isometry3f> poses;
      for (int i = 0; i < frames; ++i) poses.push_back(cands[rng() % cands.size()].T_world_cam);
      const auto k = sp::CameraIntrinsics::from_hfov(size, size, 90.0f);
      renderer.render(poses, k);  // warm-up
      std::vector<double> ms, cpu;
      for (int r = 0; r < reps; ++r) {
        const auto t0 = Clock::now();
        const double c0 = cpu_ms();
        renderer.render(poses, k);
        cpu.push_back(cpu_ms() - c0);
        ms.push_back(ms_since(t0));
      }
      const Stats s = stats(ms), c = stats(cpu);
      const double fps = frames / (s.median / 1000.0);
      const double rays = fps * size * size;
      const double rays_cpu = frames * size * size / (c.median / 1000.0);  // per CPU-second = per busy core
      const std::string key = std::to_string(size) + (threads == 1 ? "_1thread" : "_allthreads");
      std::printf("render %3dx%-3d %-11s %8.1f frames/s  %7.2f Mrays/s wall (%.2f ms/frame [%.2f, %.2f]); %6.2f Mrays per CPU-s\n",
                  size, size, threads == 1 ? "1 thread" : "all threads", fps, rays / 1e6, s.median / frames, s.min / frames,
                  s.max / frames, rays_cpu / 1e6);
      out["render_" + key] = {{"frames_per_s", fps}, {"rays_per_s", rays}, {"ms_per_frame", s.median / frames},
                              {"rays_per_cpu_s", rays_cpu}, {"cpu_ms_per_frame", c.median / frames}};
    }
  }
  for (int size : {128, 384}) {
    sp::SimulatorConfig sc;
    sc.image_width = sc.image_height = size;
    sp::Simulator sim(scene, sc);
    auto eps = sp::generate_episodes(scene, sim.navgrid(), sp::Split::train, 1, 3);
    // The full step a navigating agent pays: simulate + render the frame, integrate it into the
    // episode's TSDF (the corpus' settings: 5 cm voxels, one thread) and draw the 512 px local map
    // (16 m, heading up, with the trajectory).
    std::vector<double> render_ms, step_ms, step_cpu, fuse_ms, map_ms, full_ms, full_cpu;
    sp::TsdfConfig tc;
    tc.voxel_size = 0.05f;
    tc.num_threads = 1;
    tc.max_depth = 12.0f;
    const sp::MapStyle style;
    for (const auto& ep : eps) {
      sp::ShortestPathExpert expert(sim.navgrid(), ep.goals[0].position.head<2>(), ep.goals[0].radius);
      sim.reset({ep.start_position, ep.start_yaw});
      sp::Tsdf tsdf(tc);
      sp::MapOverlay overlay;
      while (!sim.done()) {
        const auto a = expert.next_action(sim.state().position.head<2>(), sim.state().yaw);
        const auto t0 = Clock::now();
        const double c0 = cpu_ms();
        const sp::StepResult res = sim.step(a);
        step_cpu.push_back(cpu_ms() - c0);
        step_ms.push_back(ms_since(t0));
        render_ms.push_back(sim.last_render_ms());
        const auto t1 = Clock::now();
        tsdf.integrate(res.observation.depth, res.observation.rgb, sp::intrinsics_from(sim.intrinsics()),
                       res.observation.T_world_cam);
        fuse_ms.push_back(ms_since(t1));
        const auto t2 = Clock::now();
        overlay.trajectory.push_back(sim.state().position.head<2>());
        const sp::Pose2 agent{sim.state().position.x(), sim.state().position.y(), sim.state().yaw};
        overlay.agent = agent;
        const cv::Mat map = sp::render_local_map(tsdf, agent, sim.state().position.z(), overlay, sp::MapVariant::kFull, style);
        if (map.empty()) throw std::runtime_error("bench: empty local map");
        map_ms.push_back(ms_since(t2));
        full_cpu.push_back(cpu_ms() - c0);
        full_ms.push_back(ms_since(t0));
      }
    }
    const Stats r = stats(render_ms), st = stats(step_ms), sc_cpu = stats(step_cpu);
    const Stats fu = stats(fuse_ms), mp = stats(map_ms), fl = stats(full_ms), fc = stats(full_cpu);
    std::printf("simulator step %3dx%-3d render %.2f ms wall [%.2f, %.2f], whole step %.2f ms wall, %.2f CPU-ms, %zu steps\n",
                size, size, r.median, r.min, r.max, st.median, sc_cpu.median, step_ms.size());
    std::printf("full step      %3dx%-3d simulate+render %.2f + TSDF integrate %.2f + local map %.2f = %.2f ms wall "
                "[%.2f, %.2f], %.2f CPU-ms\n",
                size, size, st.median, fu.median, mp.median, fl.median, fl.min, fl.max, fc.median);
    out["sim_step_" + std::to_string(size)] = {{"render_ms", r.median}, {"step_ms", st.median}, {"step_cpu_ms", sc_cpu.median},
                                               {"steps", step_ms.size()}};
    out["full_step_" + std::to_string(size)] = {{"step_ms", st.median}, {"integrate_ms", fu.median}, {"local_map_ms", mp.median},
                                                {"full_ms", fl.median}, {"full_cpu_ms", fc.median}};
  }
  if (json) std::cout << out.dump() << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"insightmap-scene: render and inspect a generated apartment (or a ScanNet mesh)"};
  std::uint64_t seed = 0;
  std::string out_dir, scannet_ply, scannet_txt;
  int views = 6, size = 256, episode_frames = 16, max_steps = 300, reps = 5;
  float hfov = 90.0f, ppm = 60.0f;
  bool bench = false, json = false;
  app.add_option("--seed", seed, "procedural scene seed (default 0)");
  app.add_option("--out", out_dir, "output directory for PNG/PLY/JSON files");
  app.add_option("--scannet", scannet_ply, "load this ScanNet *_vh_clean_2.ply instead of generating");
  app.add_option("--scannet-txt", scannet_txt, "ScanNet scene*.txt with axisAlignment");
  app.add_option("--views", views, "first-person views chosen by greedy coverage (1..64)");
  app.add_option("--size", size, "view width = height in pixels (16..2048)");
  app.add_option("--hfov", hfov, "horizontal field of view in degrees (0..180)");
  app.add_option("--episode-frames", episode_frames, "frames of the expert episode to save (0..200)");
  app.add_option("--max-steps", max_steps, "step limit of the expert episode (1..2000)");
  app.add_option("--ppm", ppm, "overview pixels per metre (10..200)");
  app.add_flag("--bench", bench, "print renderer/simulator throughput instead of writing files");
  app.add_option("--reps", reps, "benchmark repetitions (1..100)");
  app.add_flag("--json", json, "also print one JSON line of results");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    auto bad = [](const std::string& what, double v, const char* range) {
      std::ostringstream os;
      os << what << " " << v << " out of range " << range;
      throw std::invalid_argument(os.str());
    };
    if (views < 1 || views > 64) bad("--views", views, "1..64");
    if (size < 16 || size > 2048) bad("--size", size, "16..2048");
    if (!(hfov > 0 && hfov < 180)) bad("--hfov", hfov, "(0, 180)");
    if (episode_frames < 0 || episode_frames > 200) bad("--episode-frames", episode_frames, "0..200");
    if (max_steps < 1 || max_steps > 2000) bad("--max-steps", max_steps, "1..2000");
    if (!(ppm >= 10 && ppm <= 200)) bad("--ppm", ppm, "10..200");
    if (reps < 1 || reps > 100) bad("--reps", reps, "1..100");
    if (!bench && out_dir.empty()) throw std::invalid_argument("--out DIR is required unless --bench is given");

    sp::Scene scene = scannet_ply.empty() ? sp::generate_apartment(seed) : sp::load_scannet_scene(scannet_ply, scannet_txt);
    if (bench) return run_bench(scene, reps, json);

    const fs::path dir(out_dir);
    fs::create_directories(dir);
    nlohmann::json summary = {{"scene", scene.id}, {"split", sp::split_name(sp::split_of_seed(seed))},
                              {"triangles", scene.num_triangles()}, {"objects", scene.objects.size()},
                              {"rooms", scene.rooms.size()}};
    sp::write_ply((dir / "scene.ply").string(), scene);
    sp::save_scene_json(scene, (dir / "scene.json").string());

    sp::SimulatorConfig sc;
    sc.image_width = sc.image_height = size;
    sc.hfov_deg = hfov;
    sc.max_steps = max_steps;
    sc.nav.solid_interiors = scannet_ply.empty();  // scanned meshes are open surfaces
    sc.render = false;                              // frames are rendered in batches below
    sp::Simulator sim(scene, sc);
    const auto k = sim.intrinsics();

    // First-person views: greedy max-coverage choice among candidates.
    const auto cands = sp::candidate_views(sim.navgrid());
    if (cands.empty()) throw std::runtime_error("scene '" + scene.id + "' has no candidate views");
    const auto table = sp::compute_coverage(sim.renderer().raycaster(), cands, k);
    const auto sel = sp::select_views(table, cands, views);
    std::vector<Eigen::Isometry3f> poses;
    for (const auto& v : sel.views) poses.push_back(v.T_world_cam);
    const auto frames = sim.renderer().render(poses, k);
    for (std::size_t i = 0; i < frames.size(); ++i) {
      char name[64];
      std::snprintf(name, sizeof name, "view_%02zu_rgb.png", i);
      write_png(dir / name, rgb_to_bgr(frames[i].rgb));
      std::snprintf(name, sizeof name, "view_%02zu_depth.png", i);
      write_png(dir / name, depth_to_bgr(frames[i].depth, 8.0f));
    }
    summary["views"] = sel.indices.size();
    summary["view_coverage"] = sel.coverage.empty() ? 0.0f : sel.coverage.back();

    // One expert episode, rendered along the way.
    Overview ov{};
    std::string episode_line;
    cv::Mat top = overview(scene, sim.renderer().raycaster(), ppm, ov);
    // Procedural scenes always have objects to walk to; a raw mesh (ScanNet) has none: no episode.
    if (!scene.objects.empty()) {
      const auto eps = sp::generate_episodes(scene, sim.navgrid(), sp::split_of_seed(seed), 0, 1);
      const sp::Episode& ep = eps.front();
      sp::write_episodes((dir / "episode.json").string(), eps);
      sp::ShortestPathExpert expert(sim.navgrid(), ep.goals[0].position.head<2>(), ep.goals[0].radius);
      // Plan without rendering (sim.config().render is false), then render only the kept frames in
      // one call: memory stays bounded whatever --size and the episode length are.
      sim.reset_episode(ep);
      while (!sim.done()) sim.step(expert.next_action(sim.state().position.head<2>(), sim.state().yaw));
      const auto& states = sim.trajectory();
      const int keep = std::min<int>(episode_frames, static_cast<int>(states.size()));
      std::vector<std::size_t> idx;
      std::vector<Eigen::Isometry3f> ep_poses;
      for (int i = 0; i < keep; ++i) {
        idx.push_back(keep == 1 ? 0 : static_cast<std::size_t>(i) * (states.size() - 1) / static_cast<std::size_t>(keep - 1));
        ep_poses.push_back(sp::T_world_cam_from_pose(states[idx.back()].position, states[idx.back()].yaw, sc.camera_height));
      }
      const auto ep_rgbd = sim.renderer().render(ep_poses, k);
      std::vector<cv::Mat> ep_frames;
      for (std::size_t i = 0; i < ep_rgbd.size(); ++i) {
        cv::Mat tile = rgb_to_bgr(ep_rgbd[i].rgb);
        cv::putText(tile, "t=" + std::to_string(idx[i]), {4, 16}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(255, 255, 255), 2);
        cv::putText(tile, "t=" + std::to_string(idx[i]), {4, 16}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
        char name[64];
        std::snprintf(name, sizeof name, "episode_%03zu.png", idx[i]);
        write_png(dir / name, tile);
        ep_frames.push_back(tile);
      }
      if (!ep_frames.empty()) write_png(dir / "episode_montage.png", montage(ep_frames, 4));
      // Overview: trajectory, start/goal, numbered view locations.
      const auto& traj = sim.trajectory();
      for (std::size_t i = 1; i < traj.size(); ++i) {
        cv::line(top, ov.px(traj[i - 1].position.head<2>()), ov.px(traj[i].position.head<2>()), cv::Scalar(0, 140, 255), 2, cv::LINE_AA);
      }
      cv::circle(top, ov.px(ep.start_position.head<2>()), 6, cv::Scalar(0, 180, 0), -1, cv::LINE_AA);
      cv::circle(top, ov.px(ep.goals[0].position.head<2>()), 6, cv::Scalar(0, 0, 220), -1, cv::LINE_AA);
      const float final_d = expert.distance_to_goal(sim.state().position.head<2>());
      summary["episode"] = {{"id", ep.episode_id}, {"instruction", ep.instruction_text}, {"steps", sim.steps()},
                            {"geodesic_distance", ep.geodesic_distance}, {"final_distance", final_d}};
      char line[160];
      std::snprintf(line, sizeof line, "episode %d steps, %.2f m -> %.2f m from the goal", sim.steps(), ep.geodesic_distance, final_d);
      episode_line = std::string(line) + "\n  \"" + ep.instruction_text + "\"";
    } else {
      episode_line = "no object table, so no expert episode";
    }
    for (std::size_t i = 0; i < sel.views.size(); ++i) {
      const cv::Point p = ov.px(sel.views[i].position.head<2>());
      const Eigen::Vector2f f = sel.views[i].position.head<2>() + 0.4f * Eigen::Vector2f(std::cos(sel.views[i].yaw), std::sin(sel.views[i].yaw));
      cv::arrowedLine(top, p, ov.px(f), cv::Scalar(200, 0, 200), 2, cv::LINE_AA, 0, 0.3);
      cv::putText(top, std::to_string(i), p + cv::Point(5, -5), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(200, 0, 200), 2, cv::LINE_AA);
    }
    write_png(dir / "overview.png", top);
    std::printf("%s: %zu triangles, %zu objects, %zu rooms; %zu views (coverage %.2f); %s\n  wrote %s\n", scene.id.c_str(),
                scene.num_triangles(), scene.objects.size(), scene.rooms.size(), sel.indices.size(),
                sel.coverage.empty() ? 0.0f : sel.coverage.back(), episode_line.c_str(), dir.string().c_str());
    if (json) std::cout << summary.dump() << std::endl;
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "insightmap-scene: " << e.what() << std::endl;
    return 1;
  }
}
