#include "insightmap/spatial/map_render.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <climits>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <sstream>
#include <stdexcept>

namespace insightmap::spatial {

MapVariant parse_map_variant(const std::string& name) {
  if (name == "blank") return MapVariant::kBlank;
  if (name == "unnumbered") return MapVariant::kUnnumbered;
  if (name == "full") return MapVariant::kFull;
  if (name == "goal") return MapVariant::kGoal;
  throw std::invalid_argument("unknown map variant '" + name + "'; known: blank, unnumbered, full, goal");
}

std::string to_string(MapVariant v) {
  switch (v) {
    case MapVariant::kBlank: return "blank";
    case MapVariant::kUnnumbered: return "unnumbered";
    case MapVariant::kFull: return "full";
    case MapVariant::kGoal: return "goal";
  }
  return "?";
}

void MapStyle::validate() const {
  auto bad = [](const std::string& what) { throw std::invalid_argument("map style: " + what); };
  if (size_px < 16 || size_px > 8192) bad("size_px must be in [16, 8192], got " + std::to_string(size_px));
  if (!(local_extent_m > 0.0f)) bad("local_extent_m must be positive, got " + std::to_string(local_extent_m));
  if (!(scene_margin >= 0.0f && scene_margin < 0.5f)) {
    bad("scene_margin must be in [0, 0.5), got " + std::to_string(scene_margin));
  }
  if (!(obstacle_min >= 0.0f && agent_height > obstacle_min)) {
    bad("need 0 <= obstacle_min < agent_height, got " + std::to_string(obstacle_min) + " and " +
        std::to_string(agent_height));
  }
  if (label_scale < 0 || label_scale > 64) bad("label_scale must be in [0, 64], got " + std::to_string(label_scale));
}

Pose2 pose2_from_camera(const Eigen::Isometry3f& T_world_cam) {
  const Eigen::Vector3f fwd = T_world_cam.linear().col(2);
  Pose2 p;
  p.x = T_world_cam.translation().x();
  p.y = T_world_cam.translation().y();
  // A camera looking straight down has no floor heading; its image-up direction (-y_cam) is the
  // natural substitute.
  const Eigen::Vector3f dir = Eigen::Vector2f(fwd.x(), fwd.y()).norm() > 1e-4f
                                  ? fwd
                                  : Eigen::Vector3f(-T_world_cam.linear().col(1));
  p.yaw = std::atan2(dir.y(), dir.x());
  return p;
}

Eigen::Vector2f MapFrame::to_pixel(const Eigen::Vector2f& p) const {
  const Eigen::Vector2f up(std::cos(up_yaw), std::sin(up_yaw));
  const Eigen::Vector2f right(up.y(), -up.x());  // up rotated by -90°: seen from above
  const Eigen::Vector2f d = p - centre;
  return {0.5f * static_cast<float>(width) + d.dot(right) / metres_per_px,
          0.5f * static_cast<float>(height) - d.dot(up) / metres_per_px};
}

Eigen::Vector2f MapFrame::to_world(const Eigen::Vector2f& px) const {
  const Eigen::Vector2f up(std::cos(up_yaw), std::sin(up_yaw));
  const Eigen::Vector2f right(up.y(), -up.x());
  const float r = (px.x() - 0.5f * static_cast<float>(width)) * metres_per_px;
  const float u = (0.5f * static_cast<float>(height) - px.y()) * metres_per_px;
  return centre + right * r + up * u;
}

MapFrame local_map_frame(const Pose2& agent, const MapStyle& style) {
  style.validate();
  MapFrame f;
  f.centre = {agent.x, agent.y};
  f.up_yaw = agent.yaw;
  f.width = f.height = style.size_px;
  f.metres_per_px = style.local_extent_m / static_cast<float>(style.size_px);
  return f;
}

MapFrame scene_map_frame(const Eigen::Vector2f& lo, const Eigen::Vector2f& hi, const MapStyle& style) {
  style.validate();
  if (!(hi.array() > lo.array()).all()) {
    std::ostringstream s;
    s << "scene_map_frame: empty scene extent [" << lo.transpose() << "] .. [" << hi.transpose() << "]";
    throw std::invalid_argument(s.str());
  }
  MapFrame f;
  f.centre = 0.5f * (lo + hi);
  f.up_yaw = static_cast<float>(M_PI / 2.0);  // north (+y) up, +x right
  f.width = f.height = style.size_px;
  const float extent = (hi - lo).maxCoeff() / (1.0f - 2.0f * style.scene_margin);
  f.metres_per_px = extent / static_cast<float>(style.size_px);
  return f;
}

TopDownQuery top_down_query_for(const MapFrame& frame, float floor_z, float cell, const MapStyle& style) {
  if (!(cell > 0.0f)) throw std::invalid_argument("top_down_query_for: cell must be positive");
  Eigen::Vector2f lo = Eigen::Vector2f::Constant(INFINITY), hi = Eigen::Vector2f::Constant(-INFINITY);
  for (int c = 0; c < 4; ++c) {
    const Eigen::Vector2f px((c & 1) ? static_cast<float>(frame.width) : 0.0f,
                             (c & 2) ? static_cast<float>(frame.height) : 0.0f);
    const Eigen::Vector2f w = frame.to_world(px);
    lo = lo.cwiseMin(w);
    hi = hi.cwiseMax(w);
  }
  // Cells at the data's resolution (coarser would blur thin walls away); only a region wider
  // than 4096 cells gets coarser cells, to bound memory.
  const float extent = (hi - lo).maxCoeff();
  const float c = std::max(cell, extent / 4096.0f);
  TopDownQuery q;
  q.x_min = lo.x();
  q.y_min = lo.y();
  q.cols = std::max(1, static_cast<int>(std::ceil((hi.x() - lo.x()) / c)));
  q.rows = std::max(1, static_cast<int>(std::ceil((hi.y() - lo.y()) / c)));
  q.cell = c;
  q.floor_z = floor_z;
  q.obstacle_min = style.obstacle_min;
  q.agent_height = style.agent_height;
  return q;
}

const std::array<std::array<std::uint8_t, 5>, 10>& digit_glyphs() {
  static const std::array<std::array<std::uint8_t, 5>, 10> g = {{
      {7, 5, 5, 5, 7},  // 0
      {2, 6, 2, 2, 7},  // 1
      {7, 1, 7, 4, 7},  // 2
      {7, 1, 7, 1, 7},  // 3
      {5, 5, 7, 1, 1},  // 4
      {7, 4, 7, 1, 7},  // 5
      {7, 4, 7, 5, 7},  // 6
      {7, 1, 1, 1, 1},  // 7
      {7, 5, 7, 5, 7},  // 8
      {7, 5, 7, 1, 7},  // 9
  }};
  return g;
}

namespace {

cv::Scalar sc(const Rgb8& c) { return cv::Scalar(c[0], c[1], c[2]); }

cv::Point to_cv(const Eigen::Vector2f& px) {
  return {static_cast<int>(std::lround(px.x() - 0.5f)), static_cast<int>(std::lround(px.y() - 0.5f))};
}

void put_rgb(cv::Mat& img, int r, int c, const Rgb8& v) {
  auto* p = img.ptr<std::uint8_t>(r) + 3 * c;
  p[0] = v[0];
  p[1] = v[1];
  p[2] = v[2];
}

cv::Size label_size(int number, int s) {
  const int n = static_cast<int>(std::to_string(number).size());
  return {n * 3 * s + (n - 1) * s + 2 * s, 5 * s + 2 * s};
}

// A label box: padding `s`, digits 3s x 5s with gap s. The caller keeps it inside the image.
void draw_label(cv::Mat& img, cv::Point top_left, int number, int s, const Rgb8& fg, const Rgb8& bg) {
  const std::string digits = std::to_string(number);
  const int n = static_cast<int>(digits.size());
  const cv::Size sz = label_size(number, s);
  for (int r = 0; r < sz.height; ++r) {
    for (int c = 0; c < sz.width; ++c) {
      const int y = top_left.y + r, x = top_left.x + c;
      if (y < 0 || x < 0 || y >= img.rows || x >= img.cols) continue;
      bool on = false;
      const int gr = r - s, gc = c - s;
      if (gr >= 0 && gr < 5 * s && gc >= 0) {
        const int digit = gc / (4 * s), within = gc % (4 * s);
        if (digit < n && within < 3 * s) {
          const auto& glyph = digit_glyphs()[static_cast<std::size_t>(digits[static_cast<std::size_t>(digit)] - '0')];
          on = (glyph[static_cast<std::size_t>(gr / s)] >> (2 - within / s)) & 1;
        }
      }
      put_rgb(img, y, x, on ? fg : bg);
    }
  }
}

// Picks where a location's label goes: the first of the four corners around the dot (up-right,
// up-left, down-right, down-left) that stays inside the image and clear of labels already
// placed and of the keep-out rectangles (agent arrow, goal disc); in crowded spots the corners
// are pushed outwards step by step. If nothing is clear, the spot clear of the keep-outs with the
// least label overlap wins (and only if every spot touches a keep-out, the least-touching one).
// Greedy in location order, so deterministic.
cv::Rect place_label(const cv::Point& dot, int radius, const cv::Size& sz, const cv::Size& image,
                     const std::vector<cv::Rect>& placed, const std::vector<cv::Rect>& keep_out) {
  cv::Rect best;
  long best_keep = -1, best_overlap = -1;
  for (int push = 0; push <= 12; ++push) {
    const int g = radius + 1 + push * std::max(1, sz.height / 3);
    const std::array<cv::Point, 4> corners = {
        cv::Point{dot.x + g, dot.y - g - sz.height + 1}, cv::Point{dot.x - g - sz.width + 1, dot.y - g - sz.height + 1},
        cv::Point{dot.x + g, dot.y + g}, cv::Point{dot.x - g - sz.width + 1, dot.y + g}};
    for (cv::Point tl : corners) {
      tl.x = std::clamp(tl.x, 0, std::max(0, image.width - sz.width));
      tl.y = std::clamp(tl.y, 0, std::max(0, image.height - sz.height));
      // One pixel of margin so neighbouring boxes never touch.
      const cv::Rect r(tl, sz), grown(tl.x - 1, tl.y - 1, sz.width + 2, sz.height + 2);
      long keep = 0, overlap = 0;
      for (const cv::Rect& k : keep_out) keep += (r & k).area();
      for (const cv::Rect& p : placed) overlap += (grown & p).area();
      if (keep == 0 && overlap == 0) return r;
      if (best_keep < 0 || keep < best_keep || (keep == best_keep && overlap < best_overlap)) {
        best_keep = keep;
        best_overlap = overlap;
        best = r;
      }
    }
  }
  return best;
}

Rgb8 mix(const Rgb8& a, const Rgb8& b) {
  return {static_cast<std::uint8_t>((a[0] + b[0] + 1) / 2), static_cast<std::uint8_t>((a[1] + b[1] + 1) / 2),
          static_cast<std::uint8_t>((a[2] + b[2] + 1) / 2)};
}

void draw_geometry(cv::Mat& img, const TopDownMap& g, const MapFrame& frame, const MapStyle& style) {
  const TopDownQuery& q = g.query;
  if (g.state.size() != static_cast<std::size_t>(q.rows) * static_cast<std::size_t>(q.cols) ||
      g.top_z.size() != g.state.size() || g.top_rgb.size() != g.state.size() || !(q.cell > 0.0f)) {
    throw std::invalid_argument("render_map: geometry arrays do not match its " + std::to_string(q.cols) + "x" +
                                std::to_string(q.rows) + " query");
  }
  const float half = 0.5f * frame.metres_per_px;
  for (int r = 0; r < frame.height; ++r) {
    for (int c = 0; c < frame.width; ++c) {
      const Eigen::Vector2f w = frame.to_world({static_cast<float>(c) + 0.5f, static_cast<float>(r) + 0.5f});
      // Cells whose centres fall in the pixel's footprint; at least the cell under the centre.
      int c0 = static_cast<int>(std::ceil((w.x() - half - q.x_min) / q.cell - 0.5f));
      int c1 = static_cast<int>(std::floor((w.x() + half - q.x_min) / q.cell - 0.5f));
      int r0 = static_cast<int>(std::ceil((w.y() - half - q.y_min) / q.cell - 0.5f));
      int r1 = static_cast<int>(std::floor((w.y() + half - q.y_min) / q.cell - 0.5f));
      if (c1 < c0) c0 = c1 = static_cast<int>(std::floor((w.x() - q.x_min) / q.cell));
      if (r1 < r0) r0 = r1 = static_cast<int>(std::floor((w.y() - q.y_min) / q.cell));
      c0 = std::max(c0, 0);
      r0 = std::max(r0, 0);
      c1 = std::min(c1, q.cols - 1);
      r1 = std::min(r1, q.rows - 1);
      bool obstacle = false, free = false;
      float top = -INFINITY;
      Rgb8 top_rgb = style.free;
      for (int rr = r0; rr <= r1; ++rr) {
        for (int cc = c0; cc <= c1; ++cc) {
          const std::size_t i = g.index(rr, cc);
          obstacle |= g.state[i] == CellState::kObstacle;
          free |= g.state[i] == CellState::kFree;
          if (g.state[i] != CellState::kUnknown && g.top_z[i] > top) {  // NaN compares false
            top = g.top_z[i];
            top_rgb = g.top_rgb[i];
          }
        }
      }
      const bool coloured = style.surface_colour && std::isfinite(top);
      if (obstacle) put_rgb(img, r, c, coloured ? mix(style.obstacle, top_rgb) : style.obstacle);
      else if (free) put_rgb(img, r, c, coloured ? top_rgb : style.free);
    }
  }
}

// Arrow corners in continuous pixel coordinates: tip 0.6 L ahead of the position, back corners
// 0.4 L behind it and 3/8 L to either side (L = agent_px()).
std::array<Eigen::Vector2f, 3> agent_triangle(const MapFrame& frame, const Pose2& a, const MapStyle& style) {
  const float len = static_cast<float>(style.agent_px()) * frame.metres_per_px;
  const Eigen::Vector2f p(a.x, a.y), f(std::cos(a.yaw), std::sin(a.yaw)), l(-f.y(), f.x());
  return {frame.to_pixel(p + f * (0.6f * len)), frame.to_pixel(p - f * (0.4f * len) + l * (0.375f * len)),
          frame.to_pixel(p - f * (0.4f * len) - l * (0.375f * len))};
}

void draw_agent(cv::Mat& img, const MapFrame& frame, const Pose2& a, const MapStyle& style) {
  const auto tri = agent_triangle(frame, a, style);
  std::array<cv::Point, 3> pts;
  for (std::size_t i = 0; i < 3; ++i) pts[i] = to_cv(tri[i]);
  // Halo: a 3-px outline in the outline colour; the filled arrow then covers its inner half.
  cv::polylines(img, std::vector<cv::Point>(pts.begin(), pts.end()), true, sc(style.agent_outline), 3, cv::LINE_8);
  cv::fillConvexPoly(img, pts.data(), 3, sc(style.agent), cv::LINE_8);
}

void draw_target(cv::Mat& img, const MapFrame& frame, const TargetBox& b, const MapStyle& style) {
  const Eigen::Vector2f c(b.centre.x(), b.centre.y());
  const Eigen::Vector2f ax(std::cos(b.yaw), std::sin(b.yaw)), ay(-ax.y(), ax.x());
  const float hx = 0.5f * b.size.x(), hy = 0.5f * b.size.y();
  std::vector<cv::Point> pts;
  for (const auto& [sx, sy] : {std::pair{1.0f, 1.0f}, {-1.0f, 1.0f}, {-1.0f, -1.0f}, {1.0f, -1.0f}}) {
    pts.push_back(to_cv(frame.to_pixel(c + ax * (sx * hx) + ay * (sy * hy))));
  }
  cv::polylines(img, pts, true, sc(style.target), std::max(1, style.size_px / 128), cv::LINE_8);
}

}  // namespace

cv::Rect agent_marker_rect(const MapFrame& frame, const Pose2& agent, const MapStyle& style) {
  const auto tri = agent_triangle(frame, agent, style);
  int x0 = INT_MAX, y0 = INT_MAX, x1 = INT_MIN, y1 = INT_MIN;
  for (const auto& t : tri) {
    const cv::Point p = to_cv(t);
    x0 = std::min(x0, p.x);
    y0 = std::min(y0, p.y);
    x1 = std::max(x1, p.x);
    y1 = std::max(y1, p.y);
  }
  // The 3-px halo reaches one pixel beyond the corners; one more pixel of clearance.
  return {x0 - 2, y0 - 2, x1 - x0 + 5, y1 - y0 + 5};
}

Eigen::Vector2f goal_disc_centre(const MapFrame& frame, const Eigen::Vector2f& goal_world, const MapStyle& style) {
  const Eigen::Vector2f c(0.5f * static_cast<float>(frame.width), 0.5f * static_cast<float>(frame.height));
  const Eigen::Vector2f d = frame.to_pixel(goal_world) - c;
  const float inset = static_cast<float>(style.goal_radius()) + 0.5f;
  const float hx = std::max(0.0f, c.x() - inset), hy = std::max(0.0f, c.y() - inset);
  // Largest s <= 1 that keeps c + s d inside the inset box.
  float s = 1.0f;
  if (std::abs(d.x()) > hx) s = std::min(s, hx / std::abs(d.x()));
  if (std::abs(d.y()) > hy) s = std::min(s, hy / std::abs(d.y()));
  return c + s * d;
}

cv::Mat render_map(const TopDownMap& geometry, const MapFrame& frame, const MapOverlay& overlay, MapVariant variant,
                   const MapStyle& style) {
  style.validate();
  if (frame.width <= 0 || frame.height <= 0 || !(frame.metres_per_px > 0.0f)) {
    throw std::invalid_argument("render_map: bad frame " + std::to_string(frame.width) + "x" +
                                std::to_string(frame.height));
  }
  if (!overlay.labels.empty() && overlay.labels.size() != overlay.locations.size()) {
    throw std::invalid_argument("render_map: " + std::to_string(overlay.labels.size()) + " labels for " +
                                std::to_string(overlay.locations.size()) + " locations");
  }
  for (int l : overlay.labels) {
    if (l < 0) throw std::invalid_argument("render_map: negative label " + std::to_string(l));
  }
  cv::Mat img(frame.height, frame.width, CV_8UC3, sc(style.unknown));
  if (variant == MapVariant::kBlank) return img;
  draw_geometry(img, geometry, frame, style);
  const int lw = style.line_px();
  if (overlay.trajectory.size() >= 2) {
    std::vector<cv::Point> pts;
    for (const auto& p : overlay.trajectory) pts.push_back(to_cv(frame.to_pixel(p)));
    cv::polylines(img, pts, false, sc(style.trajectory), lw, cv::LINE_8);
  }
  if (overlay.target) draw_target(img, frame, *overlay.target, style);
  const int dot = style.dot_radius();
  for (const auto& p : overlay.locations) cv::circle(img, to_cv(frame.to_pixel(p)), dot, sc(style.location), -1, cv::LINE_8);
  std::vector<cv::Rect> keep_out;
  if (variant == MapVariant::kGoal && overlay.goal) {
    const cv::Point g = to_cv(goal_disc_centre(frame, *overlay.goal, style));
    const int r = style.goal_radius();
    cv::circle(img, g, r, sc(style.goal), -1, cv::LINE_8);
    keep_out.emplace_back(g.x - r - 1, g.y - r - 1, 2 * r + 3, 2 * r + 3);
  }
  if (overlay.agent) keep_out.push_back(agent_marker_rect(frame, *overlay.agent, style));
  if (variant == MapVariant::kFull || variant == MapVariant::kGoal) {
    const int s = style.digit_scale();
    std::vector<cv::Rect> placed;
    for (std::size_t i = 0; i < overlay.locations.size(); ++i) {
      const cv::Point p = to_cv(frame.to_pixel(overlay.locations[i]));
      const int label = overlay.labels.empty() ? static_cast<int>(i) + 1 : overlay.labels[i];
      const cv::Rect r = place_label(p, dot, label_size(label, s), img.size(), placed, keep_out);
      placed.push_back(r);
      draw_label(img, r.tl(), label, s, style.label_fg, style.label_bg);
    }
  }
  // The agent last: nothing is ever drawn over it.
  if (overlay.agent) draw_agent(img, frame, *overlay.agent, style);
  return img;
}

cv::Mat render_local_map(const Tsdf& tsdf, const Pose2& agent, float floor_z, const MapOverlay& overlay,
                         MapVariant variant, const MapStyle& style) {
  const MapFrame frame = local_map_frame(agent, style);
  const TopDownMap g = tsdf.top_down(top_down_query_for(frame, floor_z, tsdf.config().voxel_size, style));
  return render_map(g, frame, overlay, variant, style);
}

cv::Mat render_scene_map(const Tsdf& tsdf, const Eigen::Vector2f& scene_min, const Eigen::Vector2f& scene_max,
                         float floor_z, const MapOverlay& overlay, MapVariant variant, const MapStyle& style) {
  const MapFrame frame = scene_map_frame(scene_min, scene_max, style);
  const TopDownMap g = tsdf.top_down(top_down_query_for(frame, floor_z, tsdf.config().voxel_size, style));
  return render_map(g, frame, overlay, variant, style);
}

void write_map_png(const std::string& path, const cv::Mat& rgb) {
  if (rgb.type() != CV_8UC3) throw std::invalid_argument("write_map_png: need CV_8UC3 RGB");
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::string tmp = path + ".tmp.png";
  if (!cv::imwrite(tmp, bgr)) throw std::runtime_error("cannot write '" + tmp + "'");
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw std::runtime_error("cannot rename '" + tmp + "' to '" + path + "': " + ec.message());
}

}  // namespace insightmap::spatial
