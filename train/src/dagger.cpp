// DAgger (paper Sec. 5): roll the current policy out in the simulator, and from every macro state
// where its action differs from the expert's, record the example relabelled with the expert's
// macro-action; aggregate the records into a corpus directory the joint stage mixes in.
//
// The context of a rollout step is built exactly as the corpus builder's replay builds it
// (data/navigation.cpp): o_t rendered at the agent's camera and fused into the TSDF, H_t from
// tasks::sample_history over the earlier macro states, m_t the local map with trajectory and
// markers; the policy answers through the serving path (tasks::prefill_segments +
// generate_text + tasks::parse_macro_action with snapping). The relabelled m_{t+1} is the map
// drawn with the agent at the state after the EXPERT's macro-action and the trajectory extended
// by it, over the geometry fused so far (o_{t+1} of the expert's branch is not fused: the TSDF
// cannot be forked, and the policy's branch continues from the policy's action).
#include "insightmap/train/mixture.hpp"
#include "insightmap/train/trainer.hpp"

#include "insightmap/data/navigation.hpp"
#include "insightmap/model/inference.hpp"
#include "insightmap/spatial/camera.hpp"
#include "insightmap/spatial/expert.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/tasks/history.hpp"
#include "insightmap/tasks/packed_adapter.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <filesystem>
#include <random>

namespace insightmap::train {

namespace {

cv::Mat resized(const cv::Mat& rgb, int px) {
  if (rgb.cols == px && rgb.rows == px) return rgb.clone();
  cv::Mat out;
  cv::resize(rgb, out, cv::Size(px, px), 0, 0, cv::INTER_AREA);
  return out;
}

nlohmann::json state_json(const spatial::AgentState& s) {
  return nlohmann::json::array({s.position.x(), s.position.y(), s.position.z(), s.yaw});
}

// The expert's macro-action from `state`: its next low-level action repeated while it keeps
// choosing it, up to max_steps (STOP alone). `probe` is a render-free simulator used to step.
tasks::MacroAction expert_macro(spatial::Simulator& probe, const spatial::ShortestPathExpert& expert,
                                const spatial::AgentState& state, int max_steps, spatial::AgentState* after) {
  probe.reset(state);
  const spatial::Action first = expert.next_action(state.position.head<2>(), state.yaw);
  tasks::MacroAction m{first, 1};
  if (first == spatial::Action::stop) {
    *after = state;
    return m;
  }
  probe.step(first);
  while (m.steps < max_steps) {
    const auto& s = probe.state();
    if (expert.next_action(s.position.head<2>(), s.yaw) != first) break;
    probe.step(first);
    ++m.steps;
  }
  *after = probe.state();
  return m;
}

}  // namespace

DaggerReport run_dagger(const TrainConfig& cfg, const model::Bagel& policy, const model::Vae& vae,
                        const model::Tokenizer& tok, const tasks::TaskConfig& task, const std::string& out_dir,
                        std::ostream& log) {
  namespace fs = std::filesystem;
  DaggerReport rep;
  const data::NavConfig& nc = cfg.corpus.build.nav;
  fs::create_directories(out_dir);
  const std::string shard_name = std::string("shard-000000") + data::kShardSuffix;
  data::ShardWriter writer(out_dir + "/" + shard_name);
  tasks::ModelInputs inputs{&policy.cfg, &tok, &vae};
  tasks::AdapterOptions ao;
  ao.posterior_mean = true;
  const std::uint64_t nscenes = cfg.dagger.scene_last - cfg.dagger.scene_first + 1;
  std::string task_index;
  for (int e = 0; e < cfg.dagger.episodes; ++e) {
    std::uint64_t scene_seed = cfg.dagger.scene_first + static_cast<std::uint64_t>(e) % nscenes;
    // DAgger data is training data: never roll out on a validation scene.
    if (spatial::split_of_seed(scene_seed) != spatial::Split::train) continue;
    const spatial::Scene scene = spatial::generate_apartment(scene_seed);
    spatial::Simulator sim(scene, data::nav_simulator_config(nc));
    spatial::Simulator probe(scene, data::nav_simulator_config(nc));
    std::mt19937_64 rng(mix_seed(cfg.dagger.seed, static_cast<std::uint64_t>(e)));
    const std::string eid = "dagger_" + std::to_string(e);
    const auto ep = data::sample_navigation_episode(scene, sim, rng, nc, eid);
    if (!ep) continue;
    ++rep.episodes;
    const auto& goal = ep->episode.goals.at(0);
    // The corpus' own expert (nav.expert of its corpus.json), so relabels match the corpus labels.
    const spatial::ShortestPathExpert expert = data::corpus_expert(scene, sim, ep->episode, ep->goal_object, nc);
    const float cam_h = sim.config().camera_height;
    const auto intr = sim.intrinsics();
    spatial::Tsdf tsdf(data::corpus_tsdf_config(nc.voxel_size));
    std::vector<cv::Mat> obs;
    std::vector<spatial::AgentState> states;
    std::vector<Eigen::Isometry3f> poses;
    std::vector<Eigen::Vector2f> traj;
    auto observe = [&](const spatial::AgentState& s) {
      const Eigen::Isometry3f T = spatial::T_world_cam_from_pose(s.position, s.yaw, cam_h);
      const spatial::RgbdFrame f = sim.renderer().render_one(T, intr);
      tsdf.integrate(f.depth, f.rgb, spatial::intrinsics_from(intr), T);
      obs.push_back(f.rgb);
      states.push_back(s);
      poses.push_back(T);
    };
    sim.reset_episode(ep->episode);
    traj.push_back(sim.state().position.head<2>());
    observe(sim.state());
    const tasks::HistorySamplerConfig hc{nc.max_history_views, nc.history_gamma};
    bool stopped = false, policy_stopped = false;
    for (int t = 0; t < cfg.dagger.max_steps && !stopped; ++t) {
      const spatial::AgentState now = sim.state();
      data::Example ex;
      ex.task = tasks::TaskKind::navigation;
      ex.id = eid + "/" + std::to_string(t);
      ex.scene_id = scene.id;
      ex.split = "train";
      ex.instruction = ep->episode.instruction_text;
      const tasks::HistorySelection hist = tasks::sample_history(t, hc);
      for (std::size_t h = 0; h < hist.states.size(); ++h) {
        const auto s = static_cast<std::size_t>(hist.states[h]);
        tasks::LabelledView v;
        v.rgb = resized(obs[s], nc.view_px);
        v.label = hist.labels[h];
        v.position_world = states[s].position;
        v.yaw = states[s].yaw;
        ex.views.push_back(v);
        ex.view_poses.push_back(poses[s]);
      }
      ex.current = obs.back().clone();
      // The input map in the variant the policy reads (B1: the blank canvas the trainer also feeds);
      // the target map m_{t+1} below in the corpus' own variant, as the corpus' targets are.
      const tasks::MapSpec spec = tasks::map_spec(ex.views, nc.map_variant);
      ex.map = data::navigation_map(tsdf, now, traj, tasks::map_spec(ex.views, task.map_variant), nc);
      // The policy's answer, through the serving path.
      const tasks::Context c = data::to_context(ex, task, false);
      model::KvCache cache = model::make_cache(policy, 512);
      tasks::prefill_segments(policy, cache, c, 0, c.segments.size(), inputs, ao);
      model::SamplingOptions so;
      so.max_new_tokens = 16;
      const std::string text = tok.decode(model::generate_text(policy, cache, so).ids, true);
      const tasks::ActionParse parsed = tasks::parse_macro_action(text, task.macro);
      spatial::AgentState after;
      const tasks::MacroAction want = expert_macro(probe, expert, now, task.macro.max_steps, &after);
      ++rep.steps;
      const bool erred = !parsed.ok || !(parsed.action == want);
      if (erred) ++rep.errors;
      if (erred || cfg.dagger.record == "all") {
        // Relabel with the expert from where the policy went wrong (or from every state visited).
        data::Example rec = ex;
        rec.action = want;
        std::vector<Eigen::Vector2f> traj_after = traj;
        traj_after.push_back(after.position.head<2>());
        rec.target_map = data::navigation_map(tsdf, after, traj_after, spec, nc).rgb;
        rec.meta = {{"dagger", true},
                    {"episode_id", eid},
                    {"step", t},
                    {"policy_text", text},
                    {"agent_before", state_json(now)},
                    {"agent_after", state_json(after)},
                    {"history_states", hist.states}};
        writer.append(rec);
        task_index += data::task_code(tasks::TaskKind::navigation);
      }
      // Execute the policy's action (the expert's with probability beta, or when unparseable).
      const double u = static_cast<double>(rng() >> 11) * (1.0 / 9007199254740992.0);
      const tasks::MacroAction act = (!parsed.ok || u < cfg.dagger.beta) ? want : parsed.action;
      if (act.type == spatial::Action::stop) {
        stopped = true;
        policy_stopped = parsed.ok && parsed.action.type == spatial::Action::stop;
        break;
      }
      for (int k = 0; k < act.steps; ++k) {
        sim.step(act.type);
        traj.push_back(sim.state().position.head<2>());
      }
      observe(sim.state());
    }
    // A success is the policy's own STOP within the goal radius (as SR counts it): reaching the
    // goal without stopping, or stopping because the expert's action was executed, is not one.
    if (policy_stopped && expert.distance_to_goal(sim.state().position.head<2>()) <= goal.radius) ++rep.successes;
    // Plain lines (about 20 per run), so a log file reads line by line.
    const int every = std::max(1, cfg.dagger.episodes / 20);
    if ((e + 1) % every == 0 || e + 1 == cfg.dagger.episodes)
      log << "dagger: episode " << (e + 1) << "/" << cfg.dagger.episodes << ", " << rep.steps << " policy steps, "
          << rep.errors << " relabelled, " << rep.successes << " stopped at the goal" << std::endl;
  }
  rep.examples = writer.count();
  writer.finish();
  data::write_manifest(out_dir, {data::ShardSummary{shard_name, rep.examples, task_index}},
                       {{"seed", cfg.dagger.seed}, {"dagger", true}});
  return rep;
}

}  // namespace insightmap::train
