#pragma once
// Static tasks on a scene (paper Sec. 4.2-4.3): coverage-selected views, the full-scene map with
// numbered camera locations, and ScanQA-like QA, SQA3D-like situated QA and ScanRefer-like
// grounding examples whose answers are computed from the scene's object table.
//
// The scene builder (build_scene_views) is shared by the corpus and insightmapd: it works only
// from what a robot can upload (RGB-D views with poses), so a served scene is built exactly as a
// training scene is. Coverage is measured on the views' depth (the world voxels their pixels land
// in), not on the mesh, and the map spans the fused TSDF, not the mesh bounds.
//
// Directions (situated QA): from the stated position p facing yaw, an object's bearing is
// b = wrap(atan2(c - p) - yaw) with c its box centre (x-y). front |b| < 45 deg, left 45..135,
// right -135..-45, behind |b| > 135. An object within 15 deg of a sector boundary is ambiguous: a
// question is only asked when no ambiguous object could change its answer. Only objects in the
// room the speaker stands in count ("in this room").

#include "insightmap/data/example.hpp"
#include "insightmap/data/language.hpp"

#include "insightmap/spatial/scene.hpp"
#include "insightmap/spatial/simulator.hpp"
#include "insightmap/spatial/tsdf.hpp"
#include "insightmap/spatial/view_selection.hpp"

#include <functional>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <vector>

namespace insightmap::data {

struct StaticConfig {
  int view_px = 64;            // stored view side
  int render_px = 128;         // views are rendered (and fused, and checked for visibility) at this size
  int map_px = 64;             // scene map side
  float hfov_deg = 90.0f;
  int qa_views = 24;           // views of QA / situated QA contexts (TaskConfig::max_views_qa)
  int grounding_views = 16;    // the first 16 of the same greedy selection (TaskConfig::max_views_grounding)
  float candidate_spacing = 1.0f;
  int candidate_yaws = 8;
  // Coverage (build_scene_views): a view covers the world voxels of coverage_voxel metres that its
  // depth pixels land in (every coverage_stride-th pixel on both axes, depth in (0, coverage_range]).
  float coverage_voxel = 0.10f;
  int coverage_stride = 4;
  float coverage_range = 8.0f;
  float voxel_size = 0.08f;
  int min_visible_pixels = 20; // at render_px: an object counts as visible in a view from this many pixels
  tasks::MapVariant map_variant = tasks::MapVariant::full;
  void validate() const;       // throws std::invalid_argument naming the field and value
};

// One RGB-D view of a scene: what a robot uploads, or a candidate view the corpus renders.
struct SceneFrame {
  cv::Mat rgb;                      // CV_8UC3 RGB
  cv::Mat depth;                    // CV_32FC1 metres along the optical axis, 0 = no return; rgb's size
  spatial::Intrinsics intrinsics;   // of rgb / depth
  Eigen::Isometry3f T_world_cam = Eigen::Isometry3f::Identity();
};

// The selected views of one scene and the TSDF fused from them.
struct SceneViews {
  std::vector<tasks::LabelledView> views;     // selection order, labels 1..n, rgb at view_px
  std::vector<Eigen::Isometry3f> poses;       // T_world_cam per view
  std::vector<int> frame_indices;             // per view: its index in the frames handed to the builder
  std::vector<cv::Mat> instance;              // CV_32SC1 instance ids at render_px per view (corpus only)
  std::vector<float> coverage;                // fraction of covered voxels after each pick
  std::shared_ptr<spatial::Tsdf> tsdf;
  Eigen::Vector2f scene_min = Eigen::Vector2f::Zero(), scene_max = Eigen::Vector2f::Zero();  // world x-y
  float floor_z = 0.0f;
};

// Coverage of each frame from its depth (StaticConfig::coverage_*): points = the centres of every
// voxel some frame covers, in first-seen order (frames in order, pixels row-major), seen[v] sorted.
// Throws std::invalid_argument naming the frame whose images are empty, of the wrong type or size.
spatial::CoverageTable depth_coverage(const std::vector<SceneFrame>& frames, const StaticConfig& config);

// THE scene builder of the corpus and the server: greedy max coverage over depth_coverage
// (spatial::select_views: the view adding the most uncovered voxels, ties to the lower index, at most
// config.qa_views, stopping when no view adds anything), the chosen frames fused in selection order
// into a TSDF (corpus_tsdf_config(voxel_size)), their rgb resized to view_px (INTER_AREA), labels
// 1..n, position_world = the camera centre on floor_z, yaw = heading of the optical axis; the map
// spans the fused TSDF's x-y bounds. floor_z: world z of the floor the map slices.
SceneViews build_scene_views(const std::vector<SceneFrame>& frames, const StaticConfig& config, float floor_z);

// Candidate views of a generated scene (the simulator's grid, candidate_spacing x candidate_yaws, its
// camera height) rendered at render_px with hfov_deg: the frames the corpus builds a scene from.
// `instance` (optional) receives each frame's instance ids.
std::vector<SceneFrame> render_candidate_frames(const spatial::Simulator& sim, const StaticConfig& config,
                                                std::vector<cv::Mat>* instance = nullptr);

// A generated scene's static-task views: build_scene_views(render_candidate_frames(sim), config,
// grid floor), with the chosen views' instance maps.
SceneViews select_scene_views(const spatial::Scene& scene, const spatial::Simulator& sim, const StaticConfig& config);

// Full-scene map over the first `num_views` views (their markers), optionally with the target box (m*).
tasks::MapImage scene_map(const SceneViews& sv, int num_views, const std::optional<tasks::WorldBox>& target,
                          const StaticConfig& config);

// Bearing (radians, (-pi, pi], + = left) of world point c seen from p facing yaw.
float bearing(const Eigen::Vector2f& p, float yaw, const Eigen::Vector2f& c);
// "front", "left", "right", "behind" for a bearing; ambiguous set when within 15 deg of a boundary.
std::string sector_of(float bearing_rad, bool* ambiguous = nullptr);

// Each draws `count` examples (fewer only if the scene offers no question of the kind) from the
// pool of questions the scene supports, with template rewriting; calls sink per example and
// returns how many it made. `first_index` numbers the example ids.
int make_qa_examples(const spatial::Scene& scene, const SceneViews& sv, const tasks::MapImage& map,
                     const StaticConfig& config, const std::string& split, int count, std::mt19937_64& rng,
                     const std::function<void(Example&&)>& sink);
int make_situated_examples(const spatial::Scene& scene, const spatial::NavGrid& grid, const SceneViews& sv,
                           const tasks::MapImage& map, const StaticConfig& config, const std::string& split,
                           int count, std::mt19937_64& rng, const std::function<void(Example&&)>& sink);
int make_grounding_examples(const spatial::Scene& scene, const SceneViews& sv, const tasks::MapImage& map,
                            const StaticConfig& config, const std::string& split, int count, std::mt19937_64& rng,
                            const std::function<void(Example&&)>& sink);

}  // namespace insightmap::data
