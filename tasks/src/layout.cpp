#include "insightmap/tasks/layout.hpp"

#include "text_util.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <stdexcept>

namespace insightmap::tasks {

namespace {

// Longer texts than this are not instructions or questions but a bug upstream (RxR's longest
// instructions are ~3 KB).
constexpr std::size_t kMaxTextBytes = 8192;

// Byte offset of the first invalid UTF-8 sequence, or npos.
std::size_t invalid_utf8(const std::string& s) {
  std::size_t i = 0;
  const std::size_t n = s.size();
  while (i < n) {
    const auto c = static_cast<unsigned char>(s[i]);
    std::size_t len = 0;
    if (c < 0x80) len = 1;
    else if ((c & 0xE0) == 0xC0 && c >= 0xC2) len = 2;
    else if ((c & 0xF0) == 0xE0) len = 3;
    else if ((c & 0xF8) == 0xF0 && c <= 0xF4) len = 4;
    else return i;
    if (i + len > n) return i;
    for (std::size_t k = 1; k < len; ++k) {
      if ((static_cast<unsigned char>(s[i + k]) & 0xC0) != 0x80) return i;
    }
    if (len == 3) {  // overlong or surrogate
      const auto c1 = static_cast<unsigned char>(s[i + 1]);
      if ((c == 0xE0 && c1 < 0xA0) || (c == 0xED && c1 >= 0xA0)) return i;
    } else if (len == 4) {
      const auto c1 = static_cast<unsigned char>(s[i + 1]);
      if ((c == 0xF0 && c1 < 0x90) || (c == 0xF4 && c1 >= 0x90)) return i;
    }
    i += len;
  }
  return std::string::npos;
}

void check_text(const char* what, const std::string& text) {
  if (text.find_first_not_of(" \t\r\n") == std::string::npos) {
    throw std::invalid_argument(std::string(what) + " is empty");
  }
  if (text.size() > kMaxTextBytes) {
    throw std::invalid_argument(std::string(what) + " has " + std::to_string(text.size()) + " bytes; limit " +
                                std::to_string(kMaxTextBytes));
  }
  if (const std::size_t bad = invalid_utf8(text); bad != std::string::npos) {
    throw std::invalid_argument(std::string(what) + " is not valid UTF-8 at byte " + std::to_string(bad));
  }
  // "<|" opens every special token spelling; a user text containing one could close the prompt
  // split early or fake an image, so it is rejected rather than silently altered.
  if (const std::size_t p = text.find("<|"); p != std::string::npos) {
    throw std::invalid_argument(std::string(what) + " contains the special-token marker '<|' at byte " +
                                std::to_string(p));
  }
}

void check_image(const std::string& what, const cv::Mat& m) {
  if (m.empty()) throw std::invalid_argument(what + " is empty");
  if (m.type() != CV_8UC3) {
    throw std::invalid_argument(what + " has OpenCV type " + std::to_string(m.type()) + "; expected CV_8UC3 (RGB)");
  }
}

cv::Mat resized(const cv::Mat& m, const ImageSize& size) {
  if (m.cols == size.width && m.rows == size.height) return m;
  cv::Mat out;
  cv::resize(m, out, cv::Size(size.width, size.height), 0, 0, cv::INTER_AREA);
  return out;
}

Segment text_segment(std::string text, SegmentRole role = SegmentRole::prompt) {
  Segment s;
  s.kind = SegmentKind::text;
  s.role = role;
  s.text = std::move(text);
  return s;
}

Segment image_segment(SegmentKind kind, SegmentRole role, const cv::Mat& rgb, const ImageSize& size, int label = 0) {
  Segment s;
  s.kind = kind;
  s.role = role;
  s.image = resized(rgb, size);
  s.label = label;
  return s;
}

void check_views(const char* task, const std::vector<LabelledView>& views, int limit, const char* limit_name) {
  if (static_cast<int>(views.size()) > limit) {
    throw std::invalid_argument(std::string(task) + " has " + std::to_string(views.size()) + " views; TaskConfig::" +
                                limit_name + " is " + std::to_string(limit));
  }
  for (std::size_t i = 0; i < views.size(); ++i) {
    check_image(std::string(task) + " view " + std::to_string(i), views[i].rgb);
    if (views[i].label < 1) {
      throw std::invalid_argument(std::string(task) + " view " + std::to_string(i) + " has label " +
                                  std::to_string(views[i].label) + "; labels start at 1");
    }
    if (i > 0 && views[i].label <= views[i - 1].label) {
      throw std::invalid_argument(std::string(task) + " view " + std::to_string(i) + " has label " +
                                  std::to_string(views[i].label) + " after " + std::to_string(views[i - 1].label) +
                                  "; labels must increase in view order");
    }
  }
}

std::string label_list(std::vector<int> v) {
  std::string s = "{";
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
  return s + "}";
}

void check_map(const char* task, const MapImage& map, const std::vector<LabelledView>& views,
               const TaskConfig& config) {
  check_image(std::string(task) + " map", map.rgb);
  if (map.variant != config.map_variant) {
    throw std::invalid_argument(std::string(task) + " map was drawn as '" + map_variant_name(map.variant) +
                                "' but TaskConfig::map_variant is '" + map_variant_name(config.map_variant) + "'");
  }
  std::vector<int> want;
  if (map.variant == MapVariant::full || map.variant == MapVariant::goal) {
    for (const LabelledView& v : views) want.push_back(v.label);
  }
  std::vector<int> drawn = map.drawn_labels;
  std::sort(drawn.begin(), drawn.end());
  if (drawn != want) {
    throw std::invalid_argument(std::string(task) + " map shows labels " + label_list(drawn) + " but the views have " +
                                label_list(want) + " (variant '" + map_variant_name(map.variant) + "')");
  }
}

// Views each as T("Location l:") V E?; appends labels.
void add_views(Context& c, const std::vector<LabelledView>& views, const ImageSize& vit, const ImageSize& vae,
               const TaskConfig& config) {
  for (const LabelledView& v : views) {
    c.segments.push_back(text_segment(std::string(prompts::kLocation) + std::to_string(v.label) + ":"));
    c.segments.push_back(image_segment(SegmentKind::vit_image, SegmentRole::view, v.rgb, vit, v.label));
    if (config.vae_views) {
      c.segments.push_back(image_segment(SegmentKind::vae_image, SegmentRole::view, v.rgb, vae, v.label));
    }
    c.labels.push_back(v.label);
  }
}

void add_map(Context& c, const char* title, const MapImage& map, const TaskConfig& config) {
  c.segments.push_back(text_segment(title));
  if (config.vit_map) c.segments.push_back(image_segment(SegmentKind::vit_image, SegmentRole::map, map.rgb, config.map_vit));
  if (config.vae_map) c.segments.push_back(image_segment(SegmentKind::vae_image, SegmentRole::map, map.rgb, config.map_vae));
}

void add_target_text(Context& c, std::string text, const TaskConfig& config) {
  Segment s = text_segment(std::move(text), SegmentRole::target_text);
  s.loss = true;
  s.weight = config.target_text_weight;
  c.segments.push_back(std::move(s));
}

void add_target_map(Context& c, const char* what, const cv::Mat& map, const TaskConfig& config) {
  check_image(what, map);
  Segment s = image_segment(SegmentKind::vae_image, SegmentRole::target_map, map, config.map_vae);
  s.loss = true;
  c.segments.push_back(std::move(s));
}

Context scene_prefix(TaskKind task, const char* name, const SceneInput& scene, int limit, const char* limit_name,
                     const TaskConfig& config) {
  config.validate();
  check_views(name, scene.views, limit, limit_name);
  check_map(name, scene.map, scene.views, config);
  Context c;
  c.task = task;
  c.segments.push_back(text_segment(prompts::kSceneIntro));
  add_views(c, scene.views, config.scene_vit, config.scene_vae, config);
  add_map(c, prompts::kSceneMap, scene.map, config);
  c.prefix_end = c.segments.size();
  return c;
}

}  // namespace

std::string answer_from_output(std::string_view text) { return std::string(detail::trim_model_output(text)); }

MapSpec map_spec(const std::vector<LabelledView>& views, MapVariant variant) {
  MapSpec spec;
  spec.variant = variant;
  for (const LabelledView& v : views) spec.markers.push_back({v.label, v.position_world, v.yaw});
  return spec;
}

std::vector<int> drawn_labels(const MapSpec& spec) {
  std::vector<int> out;
  if (spec.variant == MapVariant::full || spec.variant == MapVariant::goal) {
    for (const MapMarker& m : spec.markers) out.push_back(m.label);
  }
  return out;
}

Context layout_navigation(const NavigationInput& in, const std::optional<NavigationTarget>& target,
                          const TaskConfig& config) {
  config.validate();
  check_text("navigation instruction", in.instruction);
  check_views("navigation history", in.history, config.max_history_views, "max_history_views");
  check_image("navigation current observation", in.current);
  check_map("navigation", in.map, in.history, config);

  Context c;
  c.task = TaskKind::navigation;
  c.segments.push_back(text_segment(std::string(prompts::kInstruction) + in.instruction));
  c.prefix_end = c.segments.size();
  add_views(c, in.history, config.history_vit, config.history_vae, config);
  c.segments.push_back(text_segment(prompts::kCurrent));
  c.segments.push_back(image_segment(SegmentKind::vit_image, SegmentRole::current_view, in.current, config.current_vit));
  if (config.vae_views) {
    c.segments.push_back(image_segment(SegmentKind::vae_image, SegmentRole::current_view, in.current, config.current_vae));
  }
  add_map(c, prompts::kMap, in.map, config);
  c.segments.push_back(text_segment(prompts::kNavQuestion));
  c.target_begin = c.segments.size();
  if (target) {
    add_target_text(c, format_macro_action(target->action, config.macro), config);
    add_target_map(c, "navigation target map m_{t+1}", target->next_map, config);
  }
  return c;
}

Context layout_qa(const QaInput& in, const std::optional<std::string>& answer, const TaskConfig& config) {
  Context c = scene_prefix(TaskKind::qa, "qa", in.scene, config.max_views_qa, "max_views_qa", config);
  check_text("qa question", in.question);
  c.segments.push_back(text_segment(std::string(prompts::kQuestion) + in.question + prompts::kAnswerHint));
  c.target_begin = c.segments.size();
  if (answer) {
    check_text("qa answer", *answer);
    add_target_text(c, *answer, config);
  }
  return c;
}

Context layout_situated_qa(const SituatedQaInput& in, const std::optional<std::string>& answer,
                           const TaskConfig& config) {
  Context c = scene_prefix(TaskKind::situated_qa, "sqa", in.scene, config.max_views_sqa, "max_views_sqa", config);
  check_text("sqa situation", in.situation);
  check_text("sqa question", in.question);
  c.segments.push_back(text_segment(std::string(prompts::kSituation) + in.situation + " " + prompts::kQuestion +
                                    in.question + prompts::kAnswerHint));
  c.target_begin = c.segments.size();
  if (answer) {
    check_text("sqa answer", *answer);
    add_target_text(c, *answer, config);
  }
  return c;
}

Context layout_grounding(const GroundingInput& in, const std::optional<GroundingTarget>& target,
                         const TaskConfig& config) {
  Context c = scene_prefix(TaskKind::grounding, "grounding", in.scene, config.max_views_grounding,
                           "max_views_grounding", config);
  check_text("grounding description", in.description);
  c.segments.push_back(text_segment(std::string(prompts::kGround) + in.description + prompts::kGroundHint));
  c.target_begin = c.segments.size();
  if (target) {
    if (std::find(c.labels.begin(), c.labels.end(), target->box.frame) == c.labels.end()) {
      throw std::invalid_argument("grounding target frame " + std::to_string(target->box.frame) +
                                  " is not a view label; labels are " + label_list(c.labels));
    }
    add_target_text(c, format_grounding(target->box, config.box_decimals), config);
    add_target_map(c, "grounding target map m*", target->target_map, config);
  }
  return c;
}

}  // namespace insightmap::tasks
