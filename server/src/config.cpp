#include "insightmap/server/config.hpp"

#include "insightmap/data/corpus.hpp"
#include "insightmap/foundation/json_integer.hpp"

#include <cmath>
#include <cstdint>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <stdexcept>
#include <type_traits>

namespace insightmap::server {

namespace {

using foundation::fits_integer;

template <typename T>
void take(const nlohmann::json& j, const char* key, T& out, const std::string& where) {
  if (!j.contains(key)) return;
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>)
    if (!fits_integer<T>(j.at(key)))
      throw std::invalid_argument(where + key + ": " + j.at(key).dump() + " is not an integer in [" +
                                  std::to_string(std::numeric_limits<T>::min()) + ", " +
                                  std::to_string(std::numeric_limits<T>::max()) + "]");
  try {
    out = j.at(key).get<T>();
  } catch (const std::exception& e) {
    throw std::invalid_argument(where + key + ": " + e.what());
  }
}

void reject_unknown(const nlohmann::json& j, const std::set<std::string>& known, const std::string& where) {
  if (!j.is_object()) throw std::invalid_argument(where + ": must be a JSON object");
  for (auto it = j.begin(); it != j.end(); ++it)
    if (!known.count(it.key())) {
      std::string list;
      for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
      throw std::invalid_argument("unknown key '" + where + it.key() + "'; known: " + list);
    }
}

}  // namespace

void ServerConfig::validate() const {
  if (domain < 0 || domain > 232) throw std::invalid_argument("domain " + std::to_string(domain) + " is out of range [0, 232]");
  if (qos != "localhost" && qos != "robot_wifi" && qos.find('/') == std::string::npos)
    throw std::invalid_argument("unknown qos '" + qos + "'; known: localhost, robot_wifi");
  if (metrics_port < -1 || metrics_port > 65535)
    throw std::invalid_argument("metrics_port " + std::to_string(metrics_port) + " is out of range [-1, 65535]");
  if (endpoint_threads < 1 || endpoint_threads > 64)
    throw std::invalid_argument("endpoint_threads must be in [1, 64] (got " + std::to_string(endpoint_threads) + ")");
  if (default_deadline_ms < 1) throw std::invalid_argument("default_deadline_ms must be >= 1");
  if (drain_timeout_ms < 0) throw std::invalid_argument("drain_timeout_ms = " + std::to_string(drain_timeout_ms) + ": must be >= 0");
  if (max_deadline_ms < default_deadline_ms)
    throw std::invalid_argument("max_deadline_ms = " + std::to_string(max_deadline_ms) +
                                ": must be >= default_deadline_ms (" + std::to_string(default_deadline_ms) + ")");
  if (max_image_px < 16) throw std::invalid_argument("max_image_px must be >= 16");
  if (exit_after_idle_s < 0) throw std::invalid_argument("exit_after_idle_s must be >= 0");
  if (decode_weights != "f32" && decode_weights != "bf16")
    throw std::invalid_argument("decode_weights '" + decode_weights + "'; valid: f32, bf16");
  scheduler.validate();
  session.validate();
  scene.validate();
}

nlohmann::json ServerConfig::to_json() const {
  return {{"checkpoint", checkpoint},
          {"random_init", random_init},
          {"reload_dir", reload_dir},
          {"domain", domain},
          {"qos", qos},
          {"security_dir", security_dir},
          {"metrics_port", metrics_port},
          {"endpoint_threads", endpoint_threads},
          {"default_deadline_ms", default_deadline_ms},
          {"max_deadline_ms", max_deadline_ms},
          {"drain_timeout_ms", drain_timeout_ms},
          {"max_image_px", max_image_px},
          {"max_requests", max_requests},
          {"exit_after_idle_s", exit_after_idle_s},
          {"log_level", log_level},
          {"decode_weights", decode_weights},
          {"scheduler",
           {{"max_queue", scheduler.max_queue},
            {"max_active", scheduler.max_active},
            {"token_budget", scheduler.token_budget},
            {"max_new_tokens", scheduler.max_new_tokens},
            {"prefix_cache", scheduler.prefix_cache},
            {"prefix_cache_entries", scheduler.prefix_cache_entries},
            {"retry_after_ms", scheduler.retry_after_ms},
            {"model_threads", scheduler.model_threads},
            {"batch_threads", scheduler.batch_threads},
            {"batch_max_wait_ms", scheduler.batch_max_wait_ms}}},
          {"session",
           {{"max_sessions", session.max_sessions},
            {"idle_timeout_ms", session.idle_timeout_ms},
            {"max_history_views", session.max_history_views},
            {"history_gamma", session.history_gamma},
            {"view_px", session.view_px},
            {"map_px", session.map_px},
            {"map_extent_m", session.map_extent_m},
            {"voxel_size", session.voxel_size},
            {"map_variant", tasks::map_variant_name(session.map_variant)},
            {"floor_z", session.floor_z},
            {"max_steps", session.max_steps}}},
          {"scene",
           {{"max_scenes", scene.max_scenes},
            {"evict_idle_ms", scene.evict_idle_ms},
            {"max_views", scene.max_views},
            {"grounding_views", scene.grounding_views},
            {"max_upload_views", scene.max_upload_views},
            {"max_proposals", scene.max_proposals},
            {"view_px", scene.view_px},
            {"map_px", scene.map_px},
            {"voxel_size", scene.voxel_size},
            {"map_variant", tasks::map_variant_name(scene.map_variant)},
            {"floor_z", scene.floor_z}}}};
}

ServerConfig ServerConfig::from_json(const nlohmann::json& j) {
  ServerConfig c;
  reject_unknown(j,
                 {"checkpoint", "random_init", "reload_dir", "domain", "qos", "security_dir", "metrics_port", "endpoint_threads", "default_deadline_ms",
                  "max_deadline_ms", "drain_timeout_ms", "max_image_px", "max_requests", "exit_after_idle_s", "log_level", "decode_weights", "scheduler", "session",
                  "scene"},
                 "");
  take(j, "checkpoint", c.checkpoint, "");
  take(j, "random_init", c.random_init, "");
  take(j, "reload_dir", c.reload_dir, "");
  take(j, "domain", c.domain, "");
  take(j, "qos", c.qos, "");
  take(j, "security_dir", c.security_dir, "");
  take(j, "metrics_port", c.metrics_port, "");
  take(j, "endpoint_threads", c.endpoint_threads, "");
  take(j, "default_deadline_ms", c.default_deadline_ms, "");
  take(j, "max_deadline_ms", c.max_deadline_ms, "");
  take(j, "drain_timeout_ms", c.drain_timeout_ms, "");
  take(j, "max_image_px", c.max_image_px, "");
  take(j, "max_requests", c.max_requests, "");
  take(j, "exit_after_idle_s", c.exit_after_idle_s, "");
  take(j, "log_level", c.log_level, "");
  take(j, "decode_weights", c.decode_weights, "");
  if (j.contains("scheduler")) {
    const auto& s = j.at("scheduler");
    reject_unknown(s, {"max_queue", "max_active", "token_budget", "max_new_tokens", "prefix_cache", "prefix_cache_entries",
                       "retry_after_ms", "model_threads", "batch_threads",
                       "batch_max_wait_ms"},
                   "scheduler.");
    take(s, "max_queue", c.scheduler.max_queue, "scheduler.");
    take(s, "max_active", c.scheduler.max_active, "scheduler.");
    take(s, "token_budget", c.scheduler.token_budget, "scheduler.");
    take(s, "max_new_tokens", c.scheduler.max_new_tokens, "scheduler.");
    take(s, "prefix_cache", c.scheduler.prefix_cache, "scheduler.");
    take(s, "prefix_cache_entries", c.scheduler.prefix_cache_entries, "scheduler.");
    take(s, "retry_after_ms", c.scheduler.retry_after_ms, "scheduler.");
    take(s, "model_threads", c.scheduler.model_threads, "scheduler.");
    take(s, "batch_threads", c.scheduler.batch_threads, "scheduler.");
    take(s, "batch_max_wait_ms", c.scheduler.batch_max_wait_ms, "scheduler.");
  }
  if (j.contains("session")) {
    const auto& s = j.at("session");
    reject_unknown(s, {"max_sessions", "idle_timeout_ms", "max_history_views", "history_gamma", "view_px", "map_px",
                       "map_extent_m", "voxel_size", "floor_z", "max_steps", "map_variant"},
                   "session.");
    if (s.contains("map_variant")) {
      if (!s["map_variant"].is_string())
        throw std::invalid_argument("session.map_variant must be a string, got " + s["map_variant"].dump());
      c.session.map_variant = tasks::parse_map_variant(s["map_variant"].get<std::string>());
    }
    take(s, "max_sessions", c.session.max_sessions, "session.");
    take(s, "idle_timeout_ms", c.session.idle_timeout_ms, "session.");
    take(s, "max_history_views", c.session.max_history_views, "session.");
    take(s, "history_gamma", c.session.history_gamma, "session.");
    take(s, "view_px", c.session.view_px, "session.");
    take(s, "map_px", c.session.map_px, "session.");
    take(s, "map_extent_m", c.session.map_extent_m, "session.");
    take(s, "voxel_size", c.session.voxel_size, "session.");
    take(s, "floor_z", c.session.floor_z, "session.");
    take(s, "max_steps", c.session.max_steps, "session.");
  }
  if (j.contains("scene")) {
    const auto& s = j.at("scene");
    reject_unknown(s, {"max_scenes", "evict_idle_ms", "max_views", "grounding_views", "max_upload_views", "max_proposals", "view_px", "map_px", "voxel_size", "floor_z",
                       "map_variant"},
                   "scene.");
    take(s, "max_scenes", c.scene.max_scenes, "scene.");
    take(s, "evict_idle_ms", c.scene.evict_idle_ms, "scene.");
    take(s, "max_views", c.scene.max_views, "scene.");
    take(s, "grounding_views", c.scene.grounding_views, "scene.");
    take(s, "max_upload_views", c.scene.max_upload_views, "scene.");
    take(s, "max_proposals", c.scene.max_proposals, "scene.");
    if (s.contains("map_variant")) {
      if (!s["map_variant"].is_string())
        throw std::invalid_argument("scene.map_variant must be a string, got " + s["map_variant"].dump());
      c.scene.map_variant = tasks::parse_map_variant(s["map_variant"].get<std::string>());
    }
    take(s, "view_px", c.scene.view_px, "scene.");
    take(s, "map_px", c.scene.map_px, "scene.");
    take(s, "voxel_size", c.scene.voxel_size, "scene.");
    take(s, "floor_z", c.scene.floor_z, "scene.");
  }
  return c;
}

ServerConfig ServerConfig::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot open server config '" + path + "'");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw std::runtime_error("server config '" + path + "' is not valid JSON: " + e.what());
  }
  try {
    return from_json(j);
  } catch (const std::exception& e) {
    throw std::runtime_error("server config '" + path + "': " + e.what());
  }
}

std::vector<std::string> apply_checkpoint_corpus(ServerConfig& config) {
  std::vector<std::string> changed;
  const nlohmann::json corpus = data::read_checkpoint_corpus(config.checkpoint);
  if (corpus.is_null()) return changed;
  data::NavConfig nav;
  data::StaticConfig statics;
  try {
    data::apply_corpus_settings(corpus, nav, statics);
  } catch (const std::exception& e) {
    throw std::runtime_error("checkpoint '" + config.checkpoint + "': " + data::kCheckpointCorpusFile + ": " + e.what());
  }
  auto set = [&](const char* name, auto& field, auto value) {
    using T = std::decay_t<decltype(field)>;
    if (field == static_cast<T>(value)) return;
    field = static_cast<T>(value);
    std::ostringstream os;
    os << name << "=" << value;
    changed.push_back(os.str());
  };
  SessionConfig& s = config.session;
  set("session.max_history_views", s.max_history_views, nav.max_history_views);
  set("session.history_gamma", s.history_gamma, nav.history_gamma);
  set("session.view_px", s.view_px, nav.view_px);
  set("session.map_px", s.map_px, nav.map_px);
  set("session.map_extent_m", s.map_extent_m, nav.map_extent_m);
  set("session.voxel_size", s.voxel_size, nav.voxel_size);
  if (s.map_variant != nav.map_variant) {
    s.map_variant = nav.map_variant;
    changed.push_back(std::string("session.map_variant=") + tasks::map_variant_name(nav.map_variant));
  }
  // Scenes are built by the corpus' scene builder with the corpus' static settings: all of them
  // (coverage, named scenes' candidate views) into scene.corpus, the configurable ones named.
  SceneConfig& sc = config.scene;
  sc.corpus = statics;
  set("scene.max_views", sc.max_views, statics.qa_views);
  set("scene.grounding_views", sc.grounding_views, statics.grounding_views);
  set("scene.view_px", sc.view_px, statics.view_px);
  set("scene.map_px", sc.map_px, statics.map_px);
  set("scene.voxel_size", sc.voxel_size, statics.voxel_size);
  if (sc.map_variant != statics.map_variant) {
    sc.map_variant = statics.map_variant;
    changed.push_back(std::string("scene.map_variant=") + tasks::map_variant_name(statics.map_variant));
  }
  config.validate();
  return changed;
}

}  // namespace insightmap::server
