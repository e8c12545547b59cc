#include "insightmap/tasks/config.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <set>
#include <sstream>
#include <stdexcept>

namespace insightmap::tasks {

const char* map_variant_name(MapVariant v) {
  switch (v) {
    case MapVariant::full: return "full";
    case MapVariant::unnumbered: return "unnumbered";
    case MapVariant::blank: return "blank";
    case MapVariant::goal: return "goal";
  }
  return "?";
}

MapVariant parse_map_variant(const std::string& name) {
  if (name == "full") return MapVariant::full;
  if (name == "unnumbered") return MapVariant::unnumbered;
  if (name == "blank") return MapVariant::blank;
  if (name == "goal") return MapVariant::goal;
  throw std::invalid_argument("unknown map variant '" + name + "'; known: full, unnumbered, blank, goal");
}

namespace {

void check_limit(const char* name, int v) {
  if (v < 0 || v > 256) {
    throw std::invalid_argument(std::string("TaskConfig::") + name + " = " + std::to_string(v) + "; valid: 0..256");
  }
}

void check_size(const char* name, const ImageSize& s, int multiple, const char* multiple_name) {
  if (s.width <= 0 || s.height <= 0 || s.width > 4096 || s.height > 4096 || s.width % multiple != 0 ||
      s.height % multiple != 0) {
    throw std::invalid_argument(std::string("TaskConfig::") + name + " = " + std::to_string(s.width) + "x" +
                                std::to_string(s.height) + "; must be 1..4096 and a multiple of " +
                                multiple_name + " = " + std::to_string(multiple));
  }
}

}  // namespace

void TaskConfig::validate() const {
  check_limit("max_history_views", max_history_views);
  check_limit("max_views_qa", max_views_qa);
  check_limit("max_views_sqa", max_views_sqa);
  check_limit("max_views_grounding", max_views_grounding);
  if (vit_patch < 1 || vit_patch > 64) {
    throw std::invalid_argument("TaskConfig::vit_patch = " + std::to_string(vit_patch) + "; valid: 1..64");
  }
  if (vae_stride < 1 || vae_stride > 128) {
    throw std::invalid_argument("TaskConfig::vae_stride = " + std::to_string(vae_stride) + "; valid: 1..128");
  }
  check_size("current_vit", current_vit, vit_patch, "vit_patch");
  check_size("history_vit", history_vit, vit_patch, "vit_patch");
  check_size("scene_vit", scene_vit, vit_patch, "vit_patch");
  check_size("map_vit", map_vit, vit_patch, "vit_patch");
  check_size("current_vae", current_vae, vae_stride, "vae_stride");
  check_size("history_vae", history_vae, vae_stride, "vae_stride");
  check_size("scene_vae", scene_vae, vae_stride, "vae_stride");
  check_size("map_vae", map_vae, vae_stride, "vae_stride");
  if (!vit_map && !vae_map) {
    throw std::invalid_argument("TaskConfig: vit_map and vae_map are both false; the map must enter somehow");
  }
  if (box_decimals < 0 || box_decimals > 6) {
    throw std::invalid_argument("TaskConfig::box_decimals = " + std::to_string(box_decimals) + "; valid: 0..6");
  }
  if (!std::isfinite(target_text_weight) || target_text_weight <= 0.0f) {
    throw std::invalid_argument("TaskConfig::target_text_weight = " + std::to_string(target_text_weight) +
                                "; must be finite and > 0");
  }
  macro.validate();
}

namespace {

std::string size_str(const ImageSize& s) { return std::to_string(s.width) + "x" + std::to_string(s.height); }

nlohmann::json size_json(const ImageSize& s) { return nlohmann::json::array({s.width, s.height}); }

ImageSize size_from(const nlohmann::json& j, const std::string& key) {
  if (!j.is_array() || j.size() != 2 || !j[0].is_number_integer() || !j[1].is_number_integer()) {
    throw std::invalid_argument("task config '" + key + "' = " + j.dump() + "; expected [width, height] integers");
  }
  return {j[0].get<int>(), j[1].get<int>()};
}

}  // namespace

std::string TaskConfig::to_string() const {
  std::ostringstream o;
  o << "max_history_views = " << max_history_views << "\n"
    << "max_views_qa = " << max_views_qa << "\n"
    << "max_views_sqa = " << max_views_sqa << "\n"
    << "max_views_grounding = " << max_views_grounding << "\n"
    << "vae_views = " << (vae_views ? "true" : "false") << "\n"
    << "vit_map = " << (vit_map ? "true" : "false") << "\n"
    << "vae_map = " << (vae_map ? "true" : "false") << "\n"
    << "current_vit = " << size_str(current_vit) << "\n"
    << "current_vae = " << size_str(current_vae) << "\n"
    << "history_vit = " << size_str(history_vit) << "\n"
    << "history_vae = " << size_str(history_vae) << "\n"
    << "scene_vit = " << size_str(scene_vit) << "\n"
    << "scene_vae = " << size_str(scene_vae) << "\n"
    << "map_vit = " << size_str(map_vit) << "\n"
    << "map_vae = " << size_str(map_vae) << "\n"
    << "vit_patch = " << vit_patch << "\n"
    << "vae_stride = " << vae_stride << "\n"
    << "map_variant = " << map_variant_name(map_variant) << "\n"
    << "macro.forward_step_m = " << macro.forward_step_m << "\n"
    << "macro.turn_step_deg = " << macro.turn_step_deg << "\n"
    << "macro.max_steps = " << macro.max_steps << "\n"
    << "box_decimals = " << box_decimals << "\n"
    << "target_text_weight = " << target_text_weight << "\n";
  return o.str();
}

nlohmann::json task_config_to_json(const TaskConfig& c) {
  return {
      {"max_history_views", c.max_history_views},
      {"max_views_qa", c.max_views_qa},
      {"max_views_sqa", c.max_views_sqa},
      {"max_views_grounding", c.max_views_grounding},
      {"vae_views", c.vae_views},
      {"vit_map", c.vit_map},
      {"vae_map", c.vae_map},
      {"current_vit", size_json(c.current_vit)},
      {"current_vae", size_json(c.current_vae)},
      {"history_vit", size_json(c.history_vit)},
      {"history_vae", size_json(c.history_vae)},
      {"scene_vit", size_json(c.scene_vit)},
      {"scene_vae", size_json(c.scene_vae)},
      {"map_vit", size_json(c.map_vit)},
      {"map_vae", size_json(c.map_vae)},
      {"vit_patch", c.vit_patch},
      {"vae_stride", c.vae_stride},
      {"map_variant", map_variant_name(c.map_variant)},
      {"macro",
       {{"forward_step_m", c.macro.forward_step_m},
        {"turn_step_deg", c.macro.turn_step_deg},
        {"max_steps", c.macro.max_steps}}},
      {"box_decimals", c.box_decimals},
      {"target_text_weight", c.target_text_weight},
  };
}

TaskConfig task_config_from_json(const nlohmann::json& j) {
  if (!j.is_object()) throw std::invalid_argument("task config must be a JSON object, got " + j.dump());
  TaskConfig c;
  const auto get_int = [&](const std::string& k, int& dst) {
    if (!j.contains(k)) return;
    if (!j[k].is_number_integer()) throw std::invalid_argument("task config '" + k + "' = " + j[k].dump() + "; expected an integer");
    dst = j[k].get<int>();
  };
  const auto get_bool = [&](const std::string& k, bool& dst) {
    if (!j.contains(k)) return;
    if (!j[k].is_boolean()) throw std::invalid_argument("task config '" + k + "' = " + j[k].dump() + "; expected true/false");
    dst = j[k].get<bool>();
  };
  const auto get_size = [&](const std::string& k, ImageSize& dst) {
    if (j.contains(k)) dst = size_from(j[k], k);
  };
  static const std::set<std::string> known = {
      "max_history_views", "max_views_qa", "max_views_sqa", "max_views_grounding", "vae_views", "vit_map",
      "vae_map", "current_vit", "current_vae", "history_vit", "history_vae", "scene_vit", "scene_vae",
      "map_vit", "map_vae", "vit_patch", "vae_stride", "map_variant", "macro", "box_decimals",
      "target_text_weight"};
  for (const auto& [k, v] : j.items()) {
    (void)v;
    if (!known.count(k)) throw std::invalid_argument("unknown task config key '" + k + "'");
  }
  get_int("max_history_views", c.max_history_views);
  get_int("max_views_qa", c.max_views_qa);
  get_int("max_views_sqa", c.max_views_sqa);
  get_int("max_views_grounding", c.max_views_grounding);
  get_bool("vae_views", c.vae_views);
  get_bool("vit_map", c.vit_map);
  get_bool("vae_map", c.vae_map);
  get_size("current_vit", c.current_vit);
  get_size("current_vae", c.current_vae);
  get_size("history_vit", c.history_vit);
  get_size("history_vae", c.history_vae);
  get_size("scene_vit", c.scene_vit);
  get_size("scene_vae", c.scene_vae);
  get_size("map_vit", c.map_vit);
  get_size("map_vae", c.map_vae);
  get_int("vit_patch", c.vit_patch);
  get_int("vae_stride", c.vae_stride);
  get_int("box_decimals", c.box_decimals);
  if (j.contains("map_variant")) {
    if (!j["map_variant"].is_string()) throw std::invalid_argument("task config 'map_variant' must be a string");
    c.map_variant = parse_map_variant(j["map_variant"].get<std::string>());
  }
  if (j.contains("target_text_weight")) {
    if (!j["target_text_weight"].is_number()) throw std::invalid_argument("task config 'target_text_weight' must be a number");
    c.target_text_weight = j["target_text_weight"].get<float>();
  }
  if (j.contains("macro")) {
    const auto& m = j["macro"];
    if (!m.is_object()) throw std::invalid_argument("task config 'macro' must be an object");
    for (const auto& [k, v] : m.items()) {
      if (k == "forward_step_m" && v.is_number()) c.macro.forward_step_m = v.get<float>();
      else if (k == "turn_step_deg" && v.is_number()) c.macro.turn_step_deg = v.get<float>();
      else if (k == "max_steps" && v.is_number_integer()) c.macro.max_steps = v.get<int>();
      else throw std::invalid_argument("task config 'macro." + k + "' = " + v.dump() + " is unknown or of the wrong type");
    }
  }
  c.validate();
  return c;
}

}  // namespace insightmap::tasks
