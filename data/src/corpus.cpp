// Corpus builder: quotas per scene, per-scene generation, parallel workers, shards + manifest.
#include "insightmap/data/corpus.hpp"

#include "insightmap/data/shard.hpp"
#include "insightmap/foundation/parallel.hpp"
#include "insightmap/spatial/procedural.hpp"

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <stdexcept>

namespace insightmap::data {

namespace {

namespace fs = std::filesystem;

// SplitMix64 finaliser: independent streams per (seed, scene, purpose).
std::uint64_t mix(std::uint64_t a, std::uint64_t b) {
  std::uint64_t z = a + 0x9e3779b97f4a7c15ull * (b + 1);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

std::string shard_name(std::uint64_t scene_seed) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "shard-%06llu%s", static_cast<unsigned long long>(scene_seed), kShardSuffix);
  return buf;
}

// n items over k bins: the first n % k bins get one more.
int share(std::size_t n, std::size_t k, std::size_t i) {
  return static_cast<int>(n / k + (i < n % k ? 1 : 0));
}

std::string duration_text(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  char buf[32];
  const long t = static_cast<long>(s + 0.5);
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ldh%02ldm", t / 3600, (t / 60) % 60);
  else std::snprintf(buf, sizeof buf, "%ldm%02lds", t / 60, t % 60);
  return buf;
}

}  // namespace

void CorpusConfig::validate() const {
  auto bad = [](const std::string& f, const std::string& v, const std::string& why) {
    throw std::invalid_argument("CorpusConfig::" + f + " = " + v + ": " + why);
  };
  if (scene_last < scene_first)
    bad("scene_last", std::to_string(scene_last), "is below scene_first " + std::to_string(scene_first));
  if (scene_last - scene_first >= 1000000) bad("scene_last", std::to_string(scene_last), "more than 10^6 scenes");
  if (examples == 0 || examples > 100000000) bad("examples", std::to_string(examples), "must be in 1..10^8");
  if (!(nav_fraction >= 0.0 && nav_fraction <= 1.0)) bad("nav_fraction", std::to_string(nav_fraction), "must be in [0, 1]");
  if (!(qa_weight >= 0 && sqa_weight >= 0 && ground_weight >= 0) || qa_weight + sqa_weight + ground_weight <= 0)
    bad("qa_weight/sqa_weight/ground_weight", std::to_string(qa_weight) + "/" + std::to_string(sqa_weight) + "/" +
                                                  std::to_string(ground_weight),
        "must be >= 0 with a positive sum");
  if (workers < 1 || workers > 256) bad("workers", std::to_string(workers), "must be in 1..256");
  if (png_compression < 0 || png_compression > 9) bad("png_compression", std::to_string(png_compression), "must be in 0..9");
  nav.validate();
  statics.validate();
}

nlohmann::json expert_json(const spatial::ExpertConfig& e) {
  constexpr float kDeg = 180.0f / 3.14159265f;
  return {{"kind", spatial::expert_kind_name(e.kind)}, {"stop_distance", e.stop_distance}, {"lookahead", e.lookahead},
          {"dead_band_deg", e.dead_band * kDeg}, {"face_tolerance_deg", e.face_tolerance * kDeg}, {"arrive_distance", e.arrive_distance},
          {"clearance_ref", e.clearance_ref}, {"clearance_weight", e.clearance_weight}};
}

spatial::ExpertConfig expert_from_json(const nlohmann::json& j) {
  if (!j.is_object()) throw std::invalid_argument("expert settings must be an object, got " + j.dump());
  constexpr float kRad = 3.14159265f / 180.0f;
  spatial::ExpertConfig e;
  if (j.contains("kind")) {
    if (!j["kind"].is_string()) throw std::invalid_argument("expert.kind is not a string: " + j["kind"].dump());
    e = j["kind"] == "legacy" ? spatial::ExpertConfig::legacy() : spatial::ExpertConfig{};
    e.kind = spatial::parse_expert_kind(j["kind"].get<std::string>());
  }
  for (const auto& [key, value] : j.items()) {
    if (key == "kind") continue;
    if (!value.is_number()) throw std::invalid_argument("expert." + key + " is not a number: " + value.dump());
    const float v = value.get<float>();
    if (key == "stop_distance") e.stop_distance = v;
    else if (key == "lookahead") e.lookahead = v;
    else if (key == "dead_band_deg") e.dead_band = v * kRad;
    else if (key == "face_tolerance_deg") e.face_tolerance = v * kRad;
    else if (key == "arrive_distance") e.arrive_distance = v;
    else if (key == "clearance_ref") e.clearance_ref = v;
    else if (key == "clearance_weight") e.clearance_weight = v;
    else throw std::invalid_argument("unknown expert key '" + key + "'; known: kind, stop_distance, lookahead, dead_band_deg, face_tolerance_deg, arrive_distance, clearance_ref, clearance_weight");
  }
  e.validate();
  return e;
}

nlohmann::json CorpusConfig::to_json() const {
  return {{"seed", seed},
          {"scenes", {scene_first, scene_last}},
          {"examples", examples},
          {"nav_fraction", nav_fraction},
          {"static_weights", {{"qa", qa_weight}, {"sqa", sqa_weight}, {"ground", ground_weight}}},
          {"png_compression", png_compression},
          {"nav",
           {{"current_px", nav.current_px}, {"view_px", nav.view_px}, {"map_px", nav.map_px},
            {"map_extent_m", nav.map_extent_m}, {"hfov_deg", nav.hfov_deg}, {"min_geodesic", nav.min_geodesic},
            {"max_geodesic", nav.max_geodesic}, {"max_history_views", nav.max_history_views},
            {"history_gamma", nav.history_gamma}, {"voxel_size", nav.voxel_size},
            {"long_fraction", nav.long_fraction}, {"map_variant", tasks::map_variant_name(nav.map_variant)},
            {"expert", expert_json(nav.expert)}}},
          {"static",
           {{"view_px", statics.view_px}, {"render_px", statics.render_px}, {"map_px", statics.map_px},
            {"hfov_deg", statics.hfov_deg}, {"qa_views", statics.qa_views},
            {"grounding_views", statics.grounding_views}, {"candidate_spacing", statics.candidate_spacing},
            {"candidate_yaws", statics.candidate_yaws}, {"coverage_voxel", statics.coverage_voxel},
            {"coverage_stride", statics.coverage_stride}, {"coverage_range", statics.coverage_range},
            {"voxel_size", statics.voxel_size}, {"map_variant", tasks::map_variant_name(statics.map_variant)}}}};
}

std::vector<std::string> apply_corpus_settings(const nlohmann::json& corpus_config, NavConfig& nav,
                                               StaticConfig& statics) {
  std::vector<std::string> applied;
  if (!corpus_config.is_object()) return applied;
  auto section = [&](const char* name) {
    return corpus_config.contains(name) && corpus_config[name].is_object() ? corpus_config[name] : nlohmann::json::object();
  };
  const nlohmann::json n = section("nav"), st = section("static");
  auto take = [&](const nlohmann::json& obj, const std::string& sec, const char* key, auto& field) {
    if (!obj.contains(key)) return;
    if (!obj[key].is_number())
      throw std::invalid_argument("corpus settings: " + sec + "." + key + " is not a number: " + obj[key].dump());
    field = obj[key].get<std::decay_t<decltype(field)>>();
    applied.push_back(sec + "." + key);
  };
  auto take_variant = [&](const nlohmann::json& obj, const std::string& sec, tasks::MapVariant& field) {
    if (!obj.contains("map_variant")) return;
    if (!obj["map_variant"].is_string())
      throw std::invalid_argument("corpus settings: " + sec + ".map_variant is not a string: " + obj["map_variant"].dump());
    field = tasks::parse_map_variant(obj["map_variant"].get<std::string>());
    applied.push_back(sec + ".map_variant");
  };
  take(n, "nav", "current_px", nav.current_px);
  take(n, "nav", "view_px", nav.view_px);
  take(n, "nav", "map_px", nav.map_px);
  take(n, "nav", "map_extent_m", nav.map_extent_m);
  take(n, "nav", "hfov_deg", nav.hfov_deg);
  take(n, "nav", "min_geodesic", nav.min_geodesic);
  take(n, "nav", "max_geodesic", nav.max_geodesic);
  take(n, "nav", "max_history_views", nav.max_history_views);
  take(n, "nav", "history_gamma", nav.history_gamma);
  take(n, "nav", "voxel_size", nav.voxel_size);
  take(n, "nav", "long_fraction", nav.long_fraction);
  take_variant(n, "nav", nav.map_variant);
  // A corpus that does not record its expert was built with the legacy one.
  nav.expert = n.contains("expert") ? expert_from_json(n["expert"]) : spatial::ExpertConfig::legacy();
  if (n.contains("expert")) applied.push_back("nav.expert");
  take(st, "static", "view_px", statics.view_px);
  take(st, "static", "render_px", statics.render_px);
  take(st, "static", "map_px", statics.map_px);
  take(st, "static", "hfov_deg", statics.hfov_deg);
  take(st, "static", "qa_views", statics.qa_views);
  take(st, "static", "grounding_views", statics.grounding_views);
  take(st, "static", "candidate_spacing", statics.candidate_spacing);
  take(st, "static", "candidate_yaws", statics.candidate_yaws);
  take(st, "static", "coverage_voxel", statics.coverage_voxel);
  take(st, "static", "coverage_stride", statics.coverage_stride);
  take(st, "static", "coverage_range", statics.coverage_range);
  take(st, "static", "voxel_size", statics.voxel_size);
  take_variant(st, "static", statics.map_variant);
  nav.validate();
  statics.validate();
  return applied;
}

nlohmann::json read_checkpoint_corpus(const std::string& checkpoint_dir) {
  return read_json_or_null(checkpoint_dir + "/" + kCheckpointCorpusFile);
}

nlohmann::json read_json_or_null(const std::string& path) {
  std::ifstream in(path);
  if (!in) return nullptr;
  try {
    nlohmann::json j;
    in >> j;
    return j;
  } catch (const std::exception& e) {
    throw std::runtime_error(path + " is not valid JSON: " + e.what());
  }
}

std::vector<SceneQuota> plan_quotas(const CorpusConfig& c) {
  c.validate();
  const std::size_t k = static_cast<std::size_t>(c.scene_last - c.scene_first + 1);
  const std::size_t nav = static_cast<std::size_t>(std::llround(static_cast<double>(c.examples) * c.nav_fraction));
  const std::size_t stat = c.examples - nav;
  const double w = c.qa_weight + c.sqa_weight + c.ground_weight;
  const std::size_t qa = static_cast<std::size_t>(std::llround(static_cast<double>(stat) * c.qa_weight / w));
  const std::size_t sqa =
      std::min(stat - qa, static_cast<std::size_t>(std::llround(static_cast<double>(stat) * c.sqa_weight / w)));
  const std::size_t ground = stat - qa - sqa;
  std::vector<SceneQuota> q(k);
  for (std::size_t i = 0; i < k; ++i) {
    q[i].scene_seed = c.scene_first + i;
    q[i].nav = share(nav, k, i);
    // Rotate the remainders so one scene does not take every task's extra example.
    q[i].qa = share(qa, k, (i + k - 1) % k);
    q[i].sqa = share(sqa, k, (i + k - 2 % k) % k);
    q[i].ground = share(ground, k, (i + k - 3 % k) % k);
  }
  return q;
}

TaskCounts generate_scene(const SceneQuota& quota, const CorpusConfig& config,
                          const std::function<void(Example&&)>& sink, const std::function<void()>& progress) {
  TaskCounts counts{{"nav", 0}, {"qa", 0}, {"sqa", 0}, {"ground", 0}};
  if (quota.total() == 0) return counts;
  const spatial::Scene scene = spatial::generate_apartment(quota.scene_seed);
  const std::string split = spatial::split_name(spatial::split_of_seed(quota.scene_seed));
  spatial::Simulator sim(scene, nav_simulator_config(config.nav));
  auto emit = [&](const char* task) {
    return [&, task](Example&& ex) {
      ++counts[task];
      sink(std::move(ex));
      if (progress) progress();
    };
  };
  const std::uint64_t base = mix(config.seed, quota.scene_seed);
  // Static tasks first compute how many they can give, so a shortfall moves to navigation.
  int nav_quota = quota.nav;
  std::vector<std::function<void()>> statics;
  int static_quota = quota.qa + quota.sqa + quota.ground;
  if (static_quota > 0) {
    std::mt19937_64 rng(mix(base, 2));
    const SceneViews sv = select_scene_views(scene, sim, config.statics);
    const tasks::MapImage qa_map = scene_map(sv, static_cast<int>(sv.views.size()), std::nullopt, config.statics);
    const int ng = std::min(config.statics.grounding_views, static_cast<int>(sv.views.size()));
    const tasks::MapImage ground_map = scene_map(sv, ng, std::nullopt, config.statics);
    int want_qa = quota.qa, want_sqa = quota.sqa, want_ground = quota.ground;
    // Order within the static share: grounding and situated (which a scene may not support) first,
    // their shortfall goes to plain QA, whose shortfall goes to navigation.
    const int g = make_grounding_examples(scene, sv, ground_map, config.statics, split, want_ground, rng, emit("ground"));
    want_qa += want_ground - g;
    const int s = make_situated_examples(scene, sim.navgrid(), sv, qa_map, config.statics, split, want_sqa, rng,
                                         emit("sqa"));
    want_qa += want_sqa - s;
    const int q = make_qa_examples(scene, sv, qa_map, config.statics, split, want_qa, rng, emit("qa"));
    nav_quota += want_qa - q;
  }
  std::mt19937_64 nav_rng(mix(base, 1));
  int failures = 0, episode = 0;
  while (nav_quota > 0 && failures < 20) {
    const std::string eid = scene.id + "/nav/" + std::to_string(episode);
    const auto ep = sample_navigation_episode(scene, sim, nav_rng, config.nav, eid);
    ++episode;
    if (!ep) {
      ++failures;
      continue;
    }
    nav_quota -= replay_navigation(scene, sim, *ep, config.nav, split, nav_quota, emit("nav"));
  }
  if (nav_quota > 0)
    throw std::runtime_error("scene " + scene.id + ": could not draw navigation episodes (" +
                             std::to_string(nav_quota) + " examples short after 20 failed draws)");
  return counts;
}

BuildReport build_corpus(const CorpusConfig& config, const std::string& out_dir, std::ostream* log) {
  config.validate();
  const auto t0 = std::chrono::steady_clock::now();
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) throw std::runtime_error("cannot create output directory " + out_dir + ": " + ec.message());
  const std::vector<SceneQuota> quotas = plan_quotas(config);
  std::vector<ShardSummary> summaries(quotas.size());
  std::vector<TaskCounts> counts(quotas.size());
  std::atomic<std::size_t> done{0};
  // A scene failed: the others stop at their next example with Stopped, which is dropped (the
  // failing scene's own exception is the one parallel_for rethrows).
  struct Stopped {};
  std::atomic<bool> stop{false};
  auto build_scene = [&](std::size_t i, int) {
    if (quotas[i].total() == 0) return;  // more scenes than examples: no empty shards
    try {
      ShardSummary& sum = summaries[i];
      sum.file = shard_name(quotas[i].scene_seed);
      ShardWriter w((fs::path(out_dir) / sum.file).string(), ShardWriterOptions{config.png_compression});
      counts[i] = generate_scene(
          quotas[i], config,
          [&](Example&& ex) {
            if (stop.load()) throw Stopped{};
            sum.task_index.push_back(task_code(ex.task));
            w.append(ex);
          },
          [&] { done.fetch_add(1); });
      w.finish();
      sum.count = w.count();
    } catch (const Stopped&) {
      return;
    } catch (...) {
      stop.store(true);
      throw;
    }
  };
  // Progress on the caller's thread; workers only bump a counter.
  const std::size_t total = config.examples;
  auto report = [&](bool final) {
    if (!log || !config.progress) return;
    const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::size_t d = done.load();
    const double rate = el > 0 ? static_cast<double>(d) / el : 0.0;
    const int width = 30, filled = static_cast<int>(width * std::min<double>(1.0, static_cast<double>(d) / total));
    *log << "\r[" << std::string(static_cast<std::size_t>(filled), '#')
         << std::string(static_cast<std::size_t>(width - filled), ' ') << "] " << d << "/" << total << "  "
         << static_cast<int>(rate * 10) / 10.0 << " ex/s  elapsed " << duration_text(el) << "  ETA "
         << (rate > 0 ? duration_text(static_cast<double>(total - std::min(d, total)) / rate) : std::string("?"))
         << "   " << (final ? "\n" : "") << std::flush;
  };
  try {
    foundation::parallel_for_polling(config.workers, quotas.size(), build_scene, [&] { report(false); },
                                     std::chrono::milliseconds(500));
  } catch (...) {
    report(true);
    throw;
  }
  report(true);
  BuildReport rep;
  rep.counts = {{"nav", 0}, {"qa", 0}, {"sqa", 0}, {"ground", 0}};
  for (const auto& c : counts)
    for (const auto& [k, v] : c) rep.counts[k] += v;
  std::vector<ShardSummary> written;
  for (const auto& s : summaries)
    if (!s.file.empty()) written.push_back(s);
  summaries.swap(written);
  for (const auto& s : summaries) {
    rep.examples += s.count;
    rep.bytes += fs::file_size(fs::path(out_dir) / s.file);
  }
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  write_manifest(out_dir, summaries, {{"seed", config.seed}, {"config", config.to_json()}});
  if (log) {
    *log << "examples " << rep.examples;
    for (const auto& [k, v] : rep.counts) *log << "  " << k << " " << v;
    *log << "\n";
  }
  return rep;
}

}  // namespace insightmap::data
