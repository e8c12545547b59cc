#pragma once
// TaskConfig: every knob of the task layout (limits, image sizes, which visual paths each image
// takes, the map ablation), with the defaults of the embedded model. Validated before use;
// printable; JSON round trip so training and serving read the same file.

#include "insightmap/tasks/actions.hpp"

#include <nlohmann/json_fwd.hpp>

#include <string>

namespace insightmap::tasks {

// Input-map ablation (paper Table "map inputs"): the map renderer draws what the variant says;
// the layout checks that the map it is given was drawn with it.
//   full       scene/local geometry + numbered observation locations + trajectory + pose
//   unnumbered the same without the location numbers
//   blank      an empty canvas of the same size (same token count, no information)
//   goal       DIAGNOSTIC, never shipped (issue 17 ladder 4(b)): full plus the episode's goal as a
//              disc on navigation maps (scene maps: as full). Needs the goal, so only the corpus
//              and the evaluation harness can draw it; a server (which never knows the goal)
//              refuses navigation with it (NavMemory::render_map throws).
enum class MapVariant { full, unnumbered, blank, goal };
const char* map_variant_name(MapVariant v);           // "full", "unnumbered", "blank", "goal"
MapVariant parse_map_variant(const std::string& name); // throws naming the value and the choices

struct ImageSize {
  int width = 0;   // pixels
  int height = 0;
  bool operator==(const ImageSize&) const = default;
};

struct TaskConfig {
  // Limits (paper Sec. 3.4 / 4): views per context.
  int max_history_views = 10;    // navigation history H_t
  int max_views_qa = 24;         // ScanQA-like
  int max_views_sqa = 24;        // SQA3D-like
  int max_views_grounding = 16;  // ScanRefer-like

  // Visual paths. ViT copies are always made (the understanding path); clean VAE copies are
  // configurable. The paper encodes first-person views and maps through both.
  bool vae_views = true;    // clean VAE copy of every view (history, current, scene views)
  bool vit_map = true;      // ViT copy of the input map
  bool vae_map = true;      // clean VAE copy of the input map

  // Sizes the model sees (the layout resizes with INTER_AREA when an input differs).
  // ViT sizes must be multiples of vit_patch, VAE sizes multiples of vae_stride.
  ImageSize current_vit{112, 112};  // navigation o_t
  ImageSize current_vae{64, 64};
  ImageSize history_vit{56, 56};    // navigation history views
  ImageSize history_vae{64, 64};
  ImageSize scene_vit{56, 56};      // static-task selected views
  ImageSize scene_vae{64, 64};
  ImageSize map_vit{112, 112};      // input map m_t / scene map
  ImageSize map_vae{128, 128};      // input map VAE copy, and the target maps m_{t+1}, m*
  int vit_patch = 14;               // model vit_config.patch_size
  int vae_stride = 16;              // model latent_downsample = VAE downsample * latent_patch_size

  MapVariant map_variant = MapVariant::full;
  MacroConfig macro;                // action text format
  int box_decimals = 2;             // grounding text decimals
  float target_text_weight = 1.0f;  // CE weight put on target text segments (trainer scales it)

  // Throws std::invalid_argument naming the bad field and its value.
  void validate() const;
  // One line per field, "name = value".
  std::string to_string() const;
};

// JSON with the field names above (map_variant as its name, sizes as [width, height]).
// from_json starts from the defaults, rejects unknown keys (naming them) and validates.
nlohmann::json task_config_to_json(const TaskConfig& config);
TaskConfig task_config_from_json(const nlohmann::json& j);

}  // namespace insightmap::tasks
