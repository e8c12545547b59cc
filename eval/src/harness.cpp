// Harness configuration, checkpoint loading, benchmark generation and the closed-loop episode.
#include "insightmap/eval/harness.hpp"

#include "insightmap/data/corpus.hpp"
#include "insightmap/data/shard.hpp"

#include "insightmap/spatial/expert.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/tasks/packed_adapter.hpp"

#include "harness_internal.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace insightmap::eval {

namespace fs = std::filesystem;

namespace {

std::uint64_t splitmix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

std::uint64_t fnv(const std::string& s) {
  std::uint64_t h = 1469598103934665603ULL;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ULL;
  return h;
}

const std::vector<std::string>& known_baselines() {
  static const std::vector<std::string> k = {"random", "forward", "expert", "blind", "mfa", "random-box"};
  return k;
}

std::vector<std::string> split_commas(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto b = item.find_first_not_of(" \t");
    const auto e = item.find_last_not_of(" \t");
    if (b != std::string::npos) out.push_back(item.substr(b, e - b + 1));
  }
  return out;
}

}  // namespace

std::uint64_t harness_mix(std::uint64_t a, std::uint64_t b) { return splitmix(a ^ splitmix(b)); }
std::uint64_t harness_hash(const std::string& s) { return fnv(s); }
std::vector<std::string> split_comma_list(const std::string& text) { return split_commas(text); }

bool is_model_policy(const std::string& name) { return name == "model" || name == "blind"; }

std::string HarnessConfig::split_label() const {
  if (scene_seeds.empty()) return split;
  return "seeds_" + std::to_string(scene_seeds.front()) + "-" + std::to_string(scene_seeds.back());
}

void HarnessConfig::validate() const {
  auto bad = [](const std::string& f, const std::string& v, const std::string& why) {
    throw std::invalid_argument("HarnessConfig::" + f + " = " + v + ": " + why);
  };
  if (scene_seeds.empty()) {
    spatial::parse_split(split);  // throws naming the split and the valid ones
    if (scenes < 1 || scenes > 1000) bad("scenes", std::to_string(scenes), "must be in 1..1000");
  }
  if (episodes < 0) bad("episodes", std::to_string(episodes), "must be >= 0");
  if (questions < 0) bad("questions", std::to_string(questions), "must be >= 0");
  if (tasks.empty()) bad("tasks", "{}", "name at least one of nav, qa, sqa, ground");
  for (const auto& b : baselines) {
    bool ok = b == "model";
    for (const auto& k : known_baselines()) ok = ok || b == k;
    if (!ok) bad("baselines", "'" + b + "'", std::string("unknown; known: ") + kBaselineNames);
  }
  if (max_low_steps < 1) bad("max_low_steps", std::to_string(max_low_steps), "must be >= 1");
  if (threads < 1 || threads > 256) bad("threads", std::to_string(threads), "must be in 1..256");
  if (figure_episodes < 0) bad("figure_episodes", std::to_string(figure_episodes), "must be >= 0");
  if (mfa_scenes < 1) bad("mfa_scenes", std::to_string(mfa_scenes), "must be >= 1");
  if (decode_tokens < 1) bad("decode_tokens", std::to_string(decode_tokens), "must be >= 1");
  nav.validate();
  statics.validate();
}

std::vector<std::uint64_t> parse_scene_seeds(const std::string& text) {
  const auto fail = [&](const std::string& why) {
    throw std::invalid_argument("--scene-seeds '" + text + "': " + why + " (expected A-B or A, e.g. 100-109)");
  };
  const auto dash = text.find('-');
  auto number = [&](const std::string& s) -> std::uint64_t {
    if (s.empty() || s.find_first_not_of("0123456789") != std::string::npos) fail("'" + s + "' is not a seed");
    try {
      return std::stoull(s);
    } catch (const std::exception&) {
      fail("'" + s + "' is out of range");
    }
    return 0;
  };
  const std::uint64_t a = number(text.substr(0, dash));
  const std::uint64_t b = dash == std::string::npos ? a : number(text.substr(dash + 1));
  if (b < a) fail("B < A");
  if (b - a >= 1000) fail("more than 1000 scenes");
  std::vector<std::uint64_t> out;
  for (std::uint64_t s = a; s <= b; ++s) out.push_back(s);
  return out;
}

std::set<tasks::TaskKind> parse_task_list(const std::string& text) {
  std::set<tasks::TaskKind> out;
  for (const auto& t : split_commas(text)) out.insert(tasks::parse_task(t));
  if (out.empty()) throw std::invalid_argument("--tasks '" + text + "': name at least one of nav, qa, sqa, ground");
  return out;
}

std::vector<std::string> parse_baseline_list(const std::string& text) {
  std::vector<std::string> out;
  for (const auto& b : split_commas(text)) {
    bool ok = false;
    for (const auto& k : known_baselines()) ok = ok || b == k;
    if (!ok) throw std::invalid_argument("unknown baseline '" + b + "'; known: " + kBaselineNames);
    bool dup = false;
    for (const auto& o : out) dup = dup || o == b;
    if (!dup) out.push_back(b);
  }
  return out;
}

tasks::NavMemoryConfig memory_config_for(const data::NavConfig& nav) {
  tasks::NavMemoryConfig m;
  m.view_px = nav.view_px;
  m.map_style = data::nav_map_style(nav);
  m.tsdf = data::corpus_tsdf_config(nav.voxel_size);
  m.history = tasks::HistorySamplerConfig{nav.max_history_views, nav.history_gamma};
  m.map_variant = nav.map_variant;
  return m;
}

// ---- checkpoint ----------------------------------------------------------------------------------

namespace {

using data::read_json_or_null;

std::string require_file(const std::string& dir, const std::string& name) {
  const std::string p = dir + "/" + name;
  if (!fs::is_regular_file(p)) throw std::runtime_error("checkpoint " + dir + ": missing " + name);
  return p;
}

// GroupNorm groups of the checkpoint's VAE: the trainer records them (train_config.vae.groups).
int vae_groups(const std::string& dir) {
  const nlohmann::json st = read_json_or_null(dir + "/trainer_state.json");
  if (st.is_object() && st.contains("train_config")) {
    const auto& tc = st["train_config"];
    if (tc.is_object() && tc.contains("vae") && tc["vae"].is_object() && tc["vae"].contains("groups"))
      return tc["vae"]["groups"].get<int>();
  }
  return 32;
}

model::Bagel load_bagel(const std::string& dir) {
  require_file(dir, "config.json");
  require_file(dir, "model.safetensors");
  return model::Bagel::load(dir);
}

}  // namespace

LoadedModel::LoadedModel(const std::string& d, const std::string& task_config_path)
    : dir(d),
      bagel(load_bagel(d)),
      tokenizer(model::Tokenizer::load(require_file(d, "tokenizer.json"))),
      vae(bagel.cfg.vae, vae_groups(d)) {
  vae.load(require_file(d, "ae.safetensors"));
  train_state = read_json_or_null(d + "/trainer_state.json");
  if (train_state.is_object() && train_state.contains("train_config")) train_config = train_state["train_config"];
  corpus = data::read_checkpoint_corpus(d);
  tasks::TaskConfig base;
  if (!task_config_path.empty()) {
    const nlohmann::json j = read_json_or_null(task_config_path);
    if (j.is_null()) throw std::runtime_error("cannot read task config " + task_config_path);
    base = tasks::task_config_from_json(j);
  } else if (const nlohmann::json j = read_json_or_null(d + "/task.json"); !j.is_null()) {
    base = tasks::task_config_from_json(j);
  } else if (train_config.is_object() && train_config.contains("task")) {
    base = tasks::task_config_from_json(train_config["task"]);
  }
  task = tasks::task_config_for_model(base, bagel.cfg);
}

std::vector<std::string> apply_checkpoint_settings(const LoadedModel& model, HarnessConfig& config) {
  std::vector<std::string> applied = data::apply_corpus_settings(model.corpus, config.nav, config.statics);
  // The task config decides the map variant the model reads; the corpus' must agree (checked by
  // run_harness), so the task's wins here.
  config.nav.map_variant = model.task.map_variant;
  config.statics.map_variant = model.task.map_variant;
  return applied;
}

// ---- benchmark -------------------------------------------------------------------------------------

namespace {

// The navigation episodes a corpus holds on `scene` (at most `limit`), rebuilt from the metadata
// of each episode's first example; the trajectory is the recorded actions replayed in `sim`.
std::vector<data::NavEpisode> corpus_episodes(const std::string& dir, const spatial::Scene& scene,
                                              spatial::Simulator& sim, const data::NavConfig& nav, int limit) {
  const data::Dataset ds(dir);
  std::vector<data::NavEpisode> out;
  for (std::size_t i : ds.indices_of(tasks::TaskKind::navigation)) {
    if (static_cast<int>(out.size()) >= limit) break;
    const nlohmann::json m = ds.get_meta(i);
    const nlohmann::json& meta = m["meta"];
    if (m.value("scene_id", std::string()) != scene.id || meta.value("step", -1) != 0) continue;
    data::NavEpisode ep;
    spatial::Episode& e = ep.episode;
    e.episode_id = meta.at("episode_id").get<std::string>();
    e.scene_id = scene.id;
    const auto st = meta.at("start").get<std::vector<float>>();
    e.start_position = Eigen::Vector3f(st.at(0), st.at(1), st.at(2));
    e.start_yaw = st.at(3);
    const auto g = meta.at("goal_position").get<std::vector<float>>();
    e.goals = {spatial::EpisodeGoal{Eigen::Vector3f(g.at(0), g.at(1), sim.navgrid().floor_z()), nav.goal_radius}};
    e.geodesic_distance = meta.value("geodesic_distance", 0.0f);
    e.instruction_text = m.at("instruction").get<std::string>();
    ep.goal_object = meta.value("goal_object", 0);
    ep.distractors = meta.value("distractors", std::vector<int>{});
    ep.nearer_distractor = meta.value("nearer_distractor", false);
    ep.style = meta.value("style", std::string("r2r")) == "rxr" ? data::InstructionStyle::long_rxr
                                                                : data::InstructionStyle::short_r2r;
    sim.reset(spatial::AgentState{e.start_position, e.start_yaw});
    for (int a : meta.at("episode_actions").get<std::vector<int>>()) {
      ep.actions.push_back(static_cast<spatial::Action>(a));
      if (!sim.done()) sim.step(ep.actions.back());
    }
    ep.trajectory = sim.trajectory();
    for (std::size_t k = 0; k < ep.trajectory.size(); k += 2) e.reference_path.push_back(ep.trajectory[k].position);
    e.reference_path.push_back(ep.trajectory.back().position);
    out.push_back(std::move(ep));
  }
  return out;
}

}  // namespace

BenchScene make_bench_scene(std::uint64_t seed, int episodes, int questions, const HarnessConfig& config) {
  BenchScene bs;
  bs.seed = seed;
  bs.split = config.scene_seeds.empty() ? config.split : spatial::split_name(spatial::split_of_seed(seed));
  bs.scene = std::make_shared<spatial::Scene>(spatial::generate_apartment(seed));
  spatial::SimulatorConfig sc = data::nav_simulator_config(config.nav);
  sc.max_steps = config.max_low_steps;
  bs.sim = std::make_shared<spatial::Simulator>(*bs.scene, sc);
  // Streams: the split label separates val_seen from train episodes on the same scenes.
  const std::uint64_t base = harness_mix(harness_mix(config.seed, seed), harness_hash(config.split_label()));
  std::mt19937_64 nav_rng(harness_mix(base, 1));
  int failures = 0, index = 0;
  if (!config.episodes_from.empty()) {
    bs.episodes = corpus_episodes(config.episodes_from, *bs.scene, *bs.sim, config.nav, episodes);
    if (bs.episodes.empty())
      throw std::runtime_error("corpus " + config.episodes_from + " has no navigation episode on scene " + bs.scene->id);
    episodes = static_cast<int>(bs.episodes.size());
  }
  while (static_cast<int>(bs.episodes.size()) < episodes && failures < 20) {
    const std::string id = bs.scene->id + "/" + config.split_label() + "/nav/" + std::to_string(index++);
    auto ep = data::sample_navigation_episode(*bs.scene, *bs.sim, nav_rng, config.nav, id);
    if (!ep) {
      ++failures;
      continue;
    }
    bs.episodes.push_back(std::move(*ep));
  }
  if (static_cast<int>(bs.episodes.size()) < episodes)
    throw std::runtime_error("scene " + bs.scene->id + ": could draw only " + std::to_string(bs.episodes.size()) +
                             " of " + std::to_string(episodes) + " navigation episodes");
  const bool want_static = questions > 0 && (config.tasks.count(tasks::TaskKind::qa) ||
                                             config.tasks.count(tasks::TaskKind::situated_qa) ||
                                             config.tasks.count(tasks::TaskKind::grounding));
  if (want_static) {
    const data::SceneViews sv = data::select_scene_views(*bs.scene, *bs.sim, config.statics);
    std::mt19937_64 rng(harness_mix(base, 2));
    auto into = [](std::vector<data::Example>& v) { return [&v](data::Example&& ex) { v.push_back(std::move(ex)); }; };
    if (config.tasks.count(tasks::TaskKind::grounding)) {
      const int ng = std::min(config.statics.grounding_views, static_cast<int>(sv.views.size()));
      const tasks::MapImage gmap = data::scene_map(sv, ng, std::nullopt, config.statics);
      data::make_grounding_examples(*bs.scene, sv, gmap, config.statics, bs.split, questions, rng, into(bs.ground));
    }
    const tasks::MapImage qmap = data::scene_map(sv, static_cast<int>(sv.views.size()), std::nullopt, config.statics);
    if (config.tasks.count(tasks::TaskKind::situated_qa))
      data::make_situated_examples(*bs.scene, bs.sim->navgrid(), sv, qmap, config.statics, bs.split, questions, rng,
                                   into(bs.sqa));
    if (config.tasks.count(tasks::TaskKind::qa))
      data::make_qa_examples(*bs.scene, sv, qmap, config.statics, bs.split, questions, rng, into(bs.qa));
  }
  return bs;
}

// ---- closed loop -----------------------------------------------------------------------------------

namespace {

Point3 point_of(const Eigen::Vector3f& p) { return Point3{p.x(), p.y(), p.z()}; }

}  // namespace

EpisodeRecord run_nav_episode(const BenchScene& bs, const data::NavEpisode& ep, const std::string& instruction,
                              NavPolicy& policy, const HarnessConfig& config, bool record_frames,
                              std::uint64_t seed, const StepObserver& observer) {
  spatial::Simulator& sim = *bs.sim;
  const spatial::Episode& e = ep.episode;
  if (e.goals.empty()) throw std::invalid_argument("episode " + e.episode_id + " has no goal");
  EpisodeRecord rec;
  rec.policy = policy.name();
  rec.episode_id = e.episode_id;
  rec.scene_id = e.scene_id;
  rec.style = data::style_name(ep.style);
  rec.instruction = instruction;

  spatial::ExpertConfig ec;
  ec.forward_step = sim.config().forward_step;
  ec.turn_angle = sim.config().turn_angle;
  const spatial::ShortestPathExpert oracle(sim.navgrid(), e.goals[0].position.head<2>(), e.goals[0].radius, ec);

  policy.begin_episode(bs, ep, seed);
  sim.reset(spatial::AgentState{e.start_position, e.start_yaw});
  const bool need_mem = policy.needs_memory() || record_frames || static_cast<bool>(observer);
  std::optional<tasks::NavMemory> mem;
  if (need_mem) {
    tasks::NavMemoryConfig mc = memory_config_for(config.nav);
    mem.emplace(mc);
    if (mc.map_variant == tasks::MapVariant::goal) mem->set_goal(e.goals[0].position);  // diagnostic maps only
    mem->add_position(sim.state().position);
    mem->observe_in(sim, sim.state());
  }
  bool stop_called = false, last_collided = false;
  for (int t = 0; !sim.done(); ++t) {
    tasks::NavigationInput in;
    if (need_mem) in = mem->input(instruction);
    if (observer) observer(t, in);
    NavStepInput si{&bs, &ep, &instruction, t, last_collided, need_mem ? &in : nullptr};
    StepRecord sr;
    sr.step = t;
    sr.before = sim.state();
    sr.decision = policy.act(si);
    rec.policy_ms += sr.decision.ms;
    if (!sr.decision.parse_ok) ++rec.parse_failures;
    if (record_frames) {
      sr.map = in.map.rgb;
      sr.current = in.current;
      for (const auto& v : in.history) {
        sr.history.push_back(v.rgb);
        sr.history_labels.push_back(v.label);
      }
    }
    const tasks::MacroAction& a = sr.decision.action;
    if (a.type == spatial::Action::stop) {
      sim.step(spatial::Action::stop);
      stop_called = true;
    } else {
      for (int k = 0; k < a.steps && !sim.done(); ++k) {
        const spatial::StepResult r = sim.step(a.type);
        sr.collided = sr.collided || r.collided;
        last_collided = r.collided;
        if (need_mem) mem->add_position(sim.state().position);
      }
    }
    if (sr.collided) ++rec.collisions;
    sr.after = sim.state();
    rec.steps.push_back(std::move(sr));
    ++rec.macro_steps;
    if (stop_called || sim.done()) break;
    if (need_mem) mem->observe_in(sim, sim.state());
  }
  NavEpisode& tr = rec.trace;
  tr.episode_id = e.episode_id;
  for (const auto& s : sim.trajectory()) {
    tr.positions.push_back(point_of(s.position));
    // The goal's distance field is sampled bilinearly and is unreachable next to obstacles (a
    // corner cell may be blocked); then the snapped point-to-point geodesic, and only if that is
    // unreachable too (agent in a disconnected pocket) the straight-line distance.
    double d = oracle.distance_to_goal(s.position.head<2>());
    if (!std::isfinite(d) || d >= 1e6)
      d = sim.navgrid().geodesic_distance(s.position.head<2>(), e.goals[0].position.head<2>());
    if (!std::isfinite(d) || d >= 1e6) d = (s.position - e.goals[0].position).head<2>().norm();
    tr.geodesic_to_goal.push_back(d);
  }
  tr.goal = point_of(e.goals[0].position);
  tr.stop_called = stop_called;
  for (const auto& p : e.reference_path) tr.gt_locations.push_back(point_of(p));
  if (tr.gt_locations.empty()) tr.gt_locations.push_back(point_of(e.start_position));
  rec.metrics = evaluate_episode(tr, e.goals[0].radius);
  return rec;
}

}  // namespace insightmap::eval
