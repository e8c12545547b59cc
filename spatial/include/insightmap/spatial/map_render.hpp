// Top-down maps of the spatial memory (paper Sec. 3.1 / 4.1), drawn with OpenCV.
//
// * Local navigation map: a fixed square region (default 16 m) centred on the agent, rotated so
//   that the agent's heading points image-up; observed geometry from the TSDF, the trajectory as
//   a line, history observation locations as dots with numeric labels, the agent as an arrow.
// * Full-scene map (static tasks): the whole scene extent, north-up (world +y up, +x right),
//   with numbered camera locations.
// * Grounding target map: the full-scene map with a target box's footprint drawn on it.
//
// Ablation variants: kBlank (background only), kUnnumbered (no location labels), kFull.
// Diagnostic variant kGoal (never shipped; issue 17 sanity ladder rung 4(b)): kFull plus the
// overlay's goal as a disc, clipped to the map border along the ray from the centre when it lies
// outside. kGoal without an overlay goal draws exactly kFull.
//
// Legibility at ViT patch scale (64-128 px maps seen through 14 px patches): every mark has a
// minimum pixel size and grows with size_px (MapStyle::*_px below). The agent arrow is drawn
// last, and labels are placed clear of it (and of the goal disc), so no label ever covers it.
// Rendering is single-threaded integer/float arithmetic with non-antialiased OpenCV primitives,
// so the same inputs give the same pixels. Images are CV_8UC3 in RGB order.
#pragma once

#include "insightmap/spatial/tsdf.hpp"

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include <algorithm>
#include <array>
#include <optional>
#include <string>
#include <vector>

namespace insightmap::spatial {

enum class MapVariant { kBlank, kUnnumbered, kFull, kGoal };
// "blank", "unnumbered", "full", "goal"; parse throws std::invalid_argument naming the valid choices.
MapVariant parse_map_variant(const std::string& name);
std::string to_string(MapVariant v);

struct MapStyle {
  int size_px = 512;              // square image side
  float local_extent_m = 16.0f;   // side of the local map's region
  float scene_margin = 0.05f;     // full-scene map: blank border, fraction of the scene extent
  // Height bands handed to Tsdf::top_down (metres above the floor).
  float obstacle_min = 0.1f;
  float agent_height = 1.5f;
  bool surface_colour = true;     // free cells take the colour of the surface seen from above
  Rgb8 unknown = {255, 255, 255};
  Rgb8 free = {200, 200, 200};     // used when surface_colour is false or no colour was seen
  Rgb8 obstacle = {40, 40, 40};    // mixed 50/50 with the surface colour when surface_colour
  Rgb8 trajectory = {30, 110, 255};
  Rgb8 location = {255, 140, 0};
  Rgb8 label_fg = {0, 0, 0};
  Rgb8 label_bg = {255, 255, 160};
  Rgb8 agent = {230, 20, 20};
  Rgb8 agent_outline = {255, 255, 255};  // 1-px halo around the arrow, so it reads on dark walls
  Rgb8 goal = {0, 200, 70};        // kGoal only
  Rgb8 target = {230, 0, 230};
  // Digit scale: 0 = automatic, max(1, size_px / 128) (3x5-pixel digits at 128 px and below).
  int label_scale = 0;

  // Throws std::invalid_argument naming the bad field and value.
  void validate() const;
  // Mark sizes in pixels (size_px -> value at 64 / 112 / 128 / 256 / 512):
  //   line_px       trajectory width          1 / 2 / 2 / 2 / 4
  //   dot_radius    location dot radius       2 / 3 / 3 / 4 / 8
  //   agent_px      arrow length, tip to back 7 / 8 / 9 / 17 / 33 (width 3/4 of it)
  //   goal_radius   goal disc radius          3 / 3 / 4 / 8 / 16
  int line_px() const { return size_px < 96 ? 1 : std::max(2, size_px / 128); }
  int dot_radius() const { return size_px < 96 ? 2 : std::max(3, size_px / 64); }
  int agent_px() const { return std::max(7, size_px / 16 + 1); }
  int goal_radius() const { return std::max(3, size_px / 32); }
  int digit_scale() const { return label_scale > 0 ? label_scale : std::max(1, size_px / 128); }
};

// A planar pose: world x, y in metres and heading yaw in radians, counter-clockwise from +x.
struct Pose2 {
  float x = 0.0f;
  float y = 0.0f;
  float yaw = 0.0f;
};
// The camera's position and the heading of its optical axis projected onto the floor.
Pose2 pose2_from_camera(const Eigen::Isometry3f& T_world_cam);

// How world x-y maps onto the image: `up_yaw` is the world direction drawn image-up,
// `centre` lands at the image centre. Continuous pixel coordinates: (0, 0) is the top-left
// corner of the top-left pixel; pixel (col, row) has its centre at (col + 0.5, row + 0.5).
struct MapFrame {
  Eigen::Vector2f centre = Eigen::Vector2f::Zero();
  float up_yaw = 0.0f;
  float metres_per_px = 1.0f;
  int width = 0;
  int height = 0;

  Eigen::Vector2f to_pixel(const Eigen::Vector2f& p_world) const;
  Eigen::Vector2f to_world(const Eigen::Vector2f& pixel) const;
};

MapFrame local_map_frame(const Pose2& agent, const MapStyle& style);      // heading up
MapFrame scene_map_frame(const Eigen::Vector2f& scene_min, const Eigen::Vector2f& scene_max,
                         const MapStyle& style);                             // north up

// The axis-aligned TopDownQuery covering the frame's whole image, at `cell` metres.
TopDownQuery top_down_query_for(const MapFrame& frame, float floor_z, float cell, const MapStyle& style);

// A target box for grounding: centre and full size in world metres, yaw about world z.
struct TargetBox {
  Eigen::Vector3f centre = Eigen::Vector3f::Zero();
  Eigen::Vector3f size = Eigen::Vector3f::Zero();
  float yaw = 0.0f;
};

struct MapOverlay {
  std::vector<Eigen::Vector2f> trajectory;  // world x-y, in order
  std::vector<Eigen::Vector2f> locations;   // history observation / camera locations
  std::vector<int> labels;                  // same length as locations, or empty = 1, 2, ...
  std::optional<Pose2> agent;               // current pose marker
  std::optional<TargetBox> target;          // grounding target footprint
  std::optional<Eigen::Vector2f> goal;      // world x-y; drawn by kGoal only
};

// Draws geometry (a TopDownMap from Tsdf::top_down, in any axis-aligned region) and the overlay
// into the frame, in this order: geometry, trajectory, target, location dots, goal (kGoal), labels
// (kFull / kGoal; never over the agent marker or the goal disc), agent arrow. Each pixel takes the cells under its footprint: obstacle if any is, else free if
// any is, else unknown. Throws std::invalid_argument on a bad style or mismatched labels.
cv::Mat render_map(const TopDownMap& geometry, const MapFrame& frame, const MapOverlay& overlay,
                   MapVariant variant, const MapStyle& style);

// Convenience: query the TSDF for the frame and render.
cv::Mat render_local_map(const Tsdf& tsdf, const Pose2& agent, float floor_z, const MapOverlay& overlay,
                         MapVariant variant, const MapStyle& style);
cv::Mat render_scene_map(const Tsdf& tsdf, const Eigen::Vector2f& scene_min, const Eigen::Vector2f& scene_max,
                         float floor_z, const MapOverlay& overlay, MapVariant variant, const MapStyle& style);

// The pixel rectangle the agent arrow (halo included) covers in `frame`; labels keep out of it.
cv::Rect agent_marker_rect(const MapFrame& frame, const Pose2& agent, const MapStyle& style);
// The goal disc's centre in continuous pixel coordinates: the goal itself, or where the ray from
// the image centre towards it meets the border inset by goal_radius() + 0.5 when it lies outside.
Eigen::Vector2f goal_disc_centre(const MapFrame& frame, const Eigen::Vector2f& goal_world, const MapStyle& style);

// The 3x5 digit font used for labels: glyph rows, bit 2 = left column. Exposed so tests can read
// labels back from pixels.
const std::array<std::array<std::uint8_t, 5>, 10>& digit_glyphs();

// Writes an RGB map as PNG (tmp + rename). Throws std::runtime_error naming the path.
void write_map_png(const std::string& path, const cv::Mat& rgb);

}  // namespace insightmap::spatial
