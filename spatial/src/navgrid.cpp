#include "insightmap/spatial/navgrid.hpp"

#include "insightmap/spatial/renderer.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <queue>
#include <stdexcept>
#include <string>

namespace insightmap::spatial {

namespace {
constexpr float kSqrt2 = 1.41421356237f;
constexpr int kDx[8] = {1, -1, 0, 0, 1, 1, -1, -1};
constexpr int kDy[8] = {0, 0, 1, -1, 1, -1, 1, -1};

// A move (dx, dy) from (x, y) is allowed if the target is navigable and, for a diagonal, both
// orthogonal neighbours are too (the agent's disc must not squeeze between two blocked cells).
inline bool move_ok(const std::vector<std::uint8_t>& nav, int W, int H, int x, int y, int k) {
  const int nx = x + kDx[k], ny = y + kDy[k];
  if (nx < 0 || ny < 0 || nx >= W || ny >= H || !nav[static_cast<std::size_t>(ny) * W + nx]) return false;
  if (k >= 4) {
    if (!nav[static_cast<std::size_t>(y) * W + nx] || !nav[static_cast<std::size_t>(ny) * W + x]) return false;
  }
  return true;
}

// Clips a polygon to z >= lo (keep_above) or z <= hi (Sutherland-Hodgman on one plane).
std::vector<Eigen::Vector3f> clip_z(const std::vector<Eigen::Vector3f>& in, float z, bool keep_above) {
  std::vector<Eigen::Vector3f> out;
  const std::size_t n = in.size();
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f& a = in[i];
    const Eigen::Vector3f& b = in[(i + 1) % n];
    const bool ia = keep_above ? a.z() >= z : a.z() <= z;
    const bool ib = keep_above ? b.z() >= z : b.z() <= z;
    if (ia) out.push_back(a);
    if (ia != ib) {
      const float t = (z - a.z()) / (b.z() - a.z());
      out.push_back(a + t * (b - a));
    }
  }
  return out;
}
}  // namespace

void NavGridConfig::validate() const {
  if (!(cell_size >= 0.01f && cell_size <= 1.0f))
    throw std::invalid_argument("navgrid cell_size " + std::to_string(cell_size) + " m must be in [0.01, 1]");
  if (!(agent_radius > 0.0f && agent_radius < 2.0f))
    throw std::invalid_argument("navgrid agent_radius " + std::to_string(agent_radius) + " m must be in (0, 2)");
  if (!(agent_height > max_climb && agent_height < 5.0f))
    throw std::invalid_argument("navgrid agent_height " + std::to_string(agent_height) + " m must be in (max_climb, 5)");
  if (!(max_climb >= 0.0f && max_climb < 1.0f))
    throw std::invalid_argument("navgrid max_climb " + std::to_string(max_climb) + " m must be in [0, 1)");
  if (floor < 0) throw std::invalid_argument("navgrid floor " + std::to_string(floor) + " must be >= 0");
  if (!(margin >= 0.0f)) throw std::invalid_argument("navgrid margin must be >= 0");
}

NavGrid::NavGrid(const Scene& scene, const NavGridConfig& config) : config_(config) {
  config_.validate();
  RayCaster caster(scene);
  build(scene, caster);
}

NavGrid::NavGrid(const Scene& scene, const RayCaster& caster, const NavGridConfig& config) : config_(config) {
  config_.validate();
  build(scene, caster);
}

NavGrid::NavGrid(int width, int height, float cell_size, Eigen::Vector2f origin, float floor_z,
                 std::vector<std::uint8_t> navigable)
    : width_(width), height_(height), cell_(cell_size), origin_(origin), floor_z_(floor_z), nav_(std::move(navigable)) {
  if (width <= 0 || height <= 0 || nav_.size() != static_cast<std::size_t>(width) * height) {
    throw std::invalid_argument("navgrid mask of " + std::to_string(nav_.size()) + " cells does not match " +
                                std::to_string(width) + "x" + std::to_string(height));
  }
  config_.cell_size = cell_size;
  config_.validate();
  for (auto& v : nav_) v = v ? 1 : 0;
  compute_clearance();
}

void NavGrid::build(const Scene& scene, const RayCaster& caster) {
  if (!scene.floors.empty() && config_.floor >= static_cast<int>(scene.floors.size())) {
    throw std::invalid_argument("navgrid floor " + std::to_string(config_.floor) + " but scene '" + scene.id +
                                "' has " + std::to_string(scene.floors.size()) + " floors");
  }
  const Eigen::AlignedBox3f b = scene.bounds();
  floor_z_ = scene.floors.empty() ? b.min().z() : scene.floors[config_.floor].z;
  cell_ = config_.cell_size;
  origin_ = b.min().head<2>() - Eigen::Vector2f::Constant(config_.margin);
  const Eigen::Vector2f extent = b.max().head<2>() - b.min().head<2>() + Eigen::Vector2f::Constant(2 * config_.margin);
  width_ = static_cast<int>(std::ceil(extent.x() / cell_));
  height_ = static_cast<int>(std::ceil(extent.y() / cell_));
  if (static_cast<long>(width_) * height_ > 64L * 1024 * 1024) {
    throw std::invalid_argument("navgrid of " + std::to_string(width_) + "x" + std::to_string(height_) +
                                " cells is too large; use a coarser cell_size than " + std::to_string(cell_));
  }
  // 1. Obstacles: every triangle part inside the body band, rasterised in cell coordinates.
  const float zlo = floor_z_ + config_.max_climb, zhi = floor_z_ + config_.agent_height;
  cv::Mat obstacle(height_, width_, CV_8U, cv::Scalar(0));
  constexpr int kShift = 4;
  const float scale = static_cast<float>(1 << kShift);
  std::vector<cv::Point> pts;
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
    const auto& tri = scene.triangles[t];
    std::vector<Eigen::Vector3f> poly = {scene.vertices[tri[0]], scene.vertices[tri[1]], scene.vertices[tri[2]]};
    const float mn = std::min({poly[0].z(), poly[1].z(), poly[2].z()});
    const float mx = std::max({poly[0].z(), poly[1].z(), poly[2].z()});
    if (mx < zlo || mn > zhi) continue;
    poly = clip_z(poly, zlo, true);
    if (poly.size() >= 3 || poly.size() == 2) poly = clip_z(poly, zhi, false);
    if (poly.empty()) continue;
    pts.clear();
    for (const auto& p : poly) {
      // Cell (i, j) is the pixel whose centre is at integer coordinates (i, j).
      const float px = (p.x() - origin_.x()) / cell_ - 0.5f, py = (p.y() - origin_.y()) / cell_ - 0.5f;
      pts.emplace_back(static_cast<int>(std::lround(px * scale)), static_cast<int>(std::lround(py * scale)));
    }
    if (pts.size() >= 3) cv::fillConvexPoly(obstacle, pts, cv::Scalar(255), cv::LINE_8, kShift);
    // Vertical faces project to segments, which fillConvexPoly may drop: draw the outline too.
    cv::polylines(obstacle, pts, true, cv::Scalar(255), 1, cv::LINE_8, kShift);
  }
  // 2. Walking surface under each cell.
  cv::Mat blocked = obstacle.clone();
  for (int j = 0; j < height_; ++j) {
    for (int i = 0; i < width_; ++i) {
      if (obstacle.at<std::uint8_t>(j, i)) continue;
      const Eigen::Vector2f c = centre_of(i, j);
      const auto hit = caster.first_hit({c.x(), c.y(), zlo}, {0, 0, -1}, 0.0f, 2.0f * config_.max_climb + 0.05f);
      const bool floor_ok = hit && std::abs(hit->point_world.z() - floor_z_) <= config_.max_climb &&
                            std::abs(hit->normal_world.z()) > 0.7f;
      if (!floor_ok) {
        blocked.at<std::uint8_t>(j, i) = 255;
        continue;
      }
      // Inside a closed solid whose top is above the band (a wardrobe, a pillar): only its outline
      // was rasterised. An upward ray from inside meets the back of a face (outward normal . up > 0).
      if (!config_.solid_interiors) continue;
      const auto up = caster.first_hit({c.x(), c.y(), zlo}, {0, 0, 1}, 0.0f, 1e30f);
      if (up) {
        const auto& tri = scene.triangles[static_cast<std::size_t>(up->triangle)];
        const Eigen::Vector3f n = (scene.vertices[tri[1]] - scene.vertices[tri[0]])
                                      .cross(scene.vertices[tri[2]] - scene.vertices[tri[0]]);
        if (up->point_world.z() <= zhi || n.z() > 0.0f) blocked.at<std::uint8_t>(j, i) = 255;
      }
    }
  }
  // 3. Dilate by the agent radius: navigable iff the nearest blocked cell centre is farther.
  cv::Mat free_mask = blocked == 0;
  cv::Mat dist;
  cv::distanceTransform(free_mask, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  nav_.assign(static_cast<std::size_t>(width_) * height_, 0);
  const float r_cells = config_.agent_radius / cell_;
  for (int j = 0; j < height_; ++j)
    for (int i = 0; i < width_; ++i) nav_[index(i, j)] = dist.at<float>(j, i) > r_cells ? 1 : 0;
  compute_clearance();
}

void NavGrid::compute_clearance() {
  cv::Mat m(height_, width_, CV_8U);
  for (int j = 0; j < height_; ++j)
    for (int i = 0; i < width_; ++i) m.at<std::uint8_t>(j, i) = nav_[index(i, j)] ? 255 : 0;
  cv::Mat dist;
  cv::distanceTransform(m, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  clearance_.resize(nav_.size());
  for (int j = 0; j < height_; ++j)
    for (int i = 0; i < width_; ++i) clearance_[index(i, j)] = dist.at<float>(j, i) * cell_;
}

Eigen::Vector2i NavGrid::cell_of(const Eigen::Vector2f& p) const {
  return {static_cast<int>(std::floor((p.x() - origin_.x()) / cell_)),
          static_cast<int>(std::floor((p.y() - origin_.y()) / cell_))};
}

Eigen::Vector2f NavGrid::centre_of(int ix, int iy) const {
  return origin_ + Eigen::Vector2f((static_cast<float>(ix) + 0.5f) * cell_, (static_cast<float>(iy) + 0.5f) * cell_);
}

bool NavGrid::navigable_at(const Eigen::Vector2f& p) const {
  const Eigen::Vector2i c = cell_of(p);
  return navigable(c.x(), c.y());
}

std::optional<Eigen::Vector2f> NavGrid::snap(const Eigen::Vector2f& p) const {
  const Eigen::Vector2i c = cell_of(p);
  if (navigable(c.x(), c.y())) return centre_of(c.x(), c.y());
  const int max_r = std::max(width_, height_);
  std::optional<Eigen::Vector2f> best;
  float best_d = 1e30f;
  for (int r = 1; r <= max_r; ++r) {
    // A hit in ring r is at least (r - 1) cells away: stop once that exceeds the best found.
    if (best && static_cast<float>(r - 1) * cell_ > best_d) break;
    for (int dy = -r; dy <= r; ++dy) {
      for (int dx = -r; dx <= r; ++dx) {
        if (std::max(std::abs(dx), std::abs(dy)) != r) continue;
        const int x = c.x() + dx, y = c.y() + dy;
        if (!navigable(x, y)) continue;
        const Eigen::Vector2f q = centre_of(x, y);
        const float d = (q - p).norm();
        if (d < best_d) { best_d = d; best = q; }
      }
    }
  }
  return best;
}

float NavGrid::clearance_at(const Eigen::Vector2f& p) const {
  const Eigen::Vector2i c = cell_of(p);
  if (!in_bounds(c.x(), c.y())) return 0.0f;
  return clearance_[index(c.x(), c.y())];
}

std::vector<int> NavGrid::components(int* count) const {
  std::vector<int> label(nav_.size(), -1);
  int n = 0;
  std::vector<int> stack;
  for (int j = 0; j < height_; ++j) {
    for (int i = 0; i < width_; ++i) {
      if (!nav_[index(i, j)] || label[index(i, j)] >= 0) continue;
      label[index(i, j)] = n;
      stack.assign(1, static_cast<int>(index(i, j)));
      while (!stack.empty()) {
        const int id = stack.back();
        stack.pop_back();
        const int x = id % width_, y = id / width_;
        for (int k = 0; k < 8; ++k) {
          if (!move_ok(nav_, width_, height_, x, y, k)) continue;
          const std::size_t ni = index(x + kDx[k], y + kDy[k]);
          if (label[ni] < 0) { label[ni] = n; stack.push_back(static_cast<int>(ni)); }
        }
      }
      ++n;
    }
  }
  if (count) *count = n;
  return label;
}

int NavGrid::num_navigable() const {
  int n = 0;
  for (auto v : nav_) n += v;
  return n;
}

std::vector<float> grid_dijkstra(int W, int H, const std::vector<std::uint8_t>& nav, int gx, int gy,
                                 const std::vector<float>* cell_cost) {
  if (nav.size() != static_cast<std::size_t>(W) * H) throw std::invalid_argument("grid_dijkstra: mask size mismatch");
  if (cell_cost && cell_cost->size() != nav.size()) throw std::invalid_argument("grid_dijkstra: cost size mismatch");
  std::vector<float> d(nav.size(), kUnreachable);
  if (gx < 0 || gy < 0 || gx >= W || gy >= H || !nav[static_cast<std::size_t>(gy) * W + gx]) return d;
  using Item = std::pair<float, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<>> pq;
  d[static_cast<std::size_t>(gy) * W + gx] = 0.0f;
  pq.emplace(0.0f, gy * W + gx);
  while (!pq.empty()) {
    const auto [du, u] = pq.top();
    pq.pop();
    if (du > d[static_cast<std::size_t>(u)]) continue;  // stale entry
    const int x = u % W, y = u / W;
    for (int k = 0; k < 8; ++k) {
      if (!move_ok(nav, W, H, x, y, k)) continue;
      const int v = (y + kDy[k]) * W + x + kDx[k];
      const float step = k < 4 ? 1.0f : kSqrt2;
      const float nd = du + (cell_cost ? step * (*cell_cost)[static_cast<std::size_t>(v)] : step);
      if (nd < d[static_cast<std::size_t>(v)]) {
        d[static_cast<std::size_t>(v)] = nd;
        pq.emplace(nd, v);
      }
    }
  }
  return d;
}

std::vector<float> NavGrid::distance_field(const Eigen::Vector2f& goal) const {
  const auto g = snap(goal);
  if (!g || (*g - goal).norm() > 1.0f) {
    throw std::invalid_argument("goal (" + std::to_string(goal.x()) + ", " + std::to_string(goal.y()) +
                                ") is not within 1 m of a navigable cell");
  }
  const Eigen::Vector2i c = cell_of(*g);
  std::vector<float> d = grid_dijkstra(width_, height_, nav_, c.x(), c.y());
  for (auto& v : d) if (v != kUnreachable) v *= cell_;
  return d;
}

std::vector<float> NavGrid::steering_field(const Eigen::Vector2f& goal, float clearance_ref, float weight) const {
  if (!(clearance_ref > 0.0f) || !(weight >= 0.0f))
    throw std::invalid_argument("steering_field: clearance_ref " + std::to_string(clearance_ref) + " must be > 0, weight " +
                                std::to_string(weight) + " >= 0");
  const auto g = snap(goal);
  if (!g || (*g - goal).norm() > 1.0f) {
    throw std::invalid_argument("goal (" + std::to_string(goal.x()) + ", " + std::to_string(goal.y()) +
                                ") is not within 1 m of a navigable cell");
  }
  std::vector<float> cost(nav_.size());
  for (std::size_t i = 0; i < cost.size(); ++i) cost[i] = 1.0f + weight * std::max(0.0f, 1.0f - clearance_[i] / clearance_ref);
  const Eigen::Vector2i c = cell_of(*g);
  return grid_dijkstra(width_, height_, nav_, c.x(), c.y(), &cost);
}

float NavGrid::geodesic_distance(const Eigen::Vector2f& a, const Eigen::Vector2f& b) const {
  const auto sa = snap(a), sb = snap(b);
  if (!sa || !sb) return kUnreachable;
  const Eigen::Vector2i ca = cell_of(*sa), cb = cell_of(*sb);
  if (ca == cb) return (a - b).norm();
  const std::vector<float> d = grid_dijkstra(width_, height_, nav_, cb.x(), cb.y());
  const float cells = d[index(ca.x(), ca.y())];
  if (cells == kUnreachable) return kUnreachable;
  return cells * cell_ + (a - *sa).norm() + (b - *sb).norm();
}

std::vector<Eigen::Vector2f> NavGrid::shortest_path(const Eigen::Vector2f& a, const Eigen::Vector2f& b) const {
  const auto sa = snap(a), sb = snap(b);
  if (!sa || !sb) return {};
  const Eigen::Vector2i cb = cell_of(*sb);
  const std::vector<float> d = grid_dijkstra(width_, height_, nav_, cb.x(), cb.y());
  Eigen::Vector2i c = cell_of(*sa);
  if (d[index(c.x(), c.y())] == kUnreachable) return {};
  std::vector<Eigen::Vector2f> path = {centre_of(c.x(), c.y())};
  // Descend the field: each step goes to the neighbour with the smallest distance, which Dijkstra
  // guarantees is strictly smaller until the goal cell.
  while (c != cb) {
    int best = -1;
    float bd = d[index(c.x(), c.y())];
    for (int k = 0; k < 8; ++k) {
      if (!move_ok(nav_, width_, height_, c.x(), c.y(), k)) continue;
      const float v = d[index(c.x() + kDx[k], c.y() + kDy[k])];
      if (v < bd) { bd = v; best = k; }
    }
    if (best < 0) break;
    c += Eigen::Vector2i(kDx[best], kDy[best]);
    path.push_back(centre_of(c.x(), c.y()));
  }
  return path;
}

float NavGrid::sample(const std::vector<float>& field, const Eigen::Vector2f& p) const {
  if (field.size() != nav_.size()) throw std::invalid_argument("navgrid sample: field size mismatch");
  const float fx = (p.x() - origin_.x()) / cell_ - 0.5f, fy = (p.y() - origin_.y()) / cell_ - 0.5f;
  const int x0 = static_cast<int>(std::floor(fx)), y0 = static_cast<int>(std::floor(fy));
  const float tx = fx - static_cast<float>(x0), ty = fy - static_cast<float>(y0);
  float acc = 0.0f;
  bool all = true;
  for (int k = 0; k < 4; ++k) {
    const int x = x0 + (k & 1), y = y0 + (k >> 1);
    if (!in_bounds(x, y) || field[index(x, y)] == kUnreachable) { all = false; break; }
    acc += ((k & 1) ? tx : 1 - tx) * ((k >> 1) ? ty : 1 - ty) * field[index(x, y)];
  }
  if (all) return acc;
  // Next to blocked cells: the containing cell's value plus the offset from its centre.
  const Eigen::Vector2i c = cell_of(p);
  if (!in_bounds(c.x(), c.y())) return kUnreachable;
  const float v = field[index(c.x(), c.y())];
  return v == kUnreachable ? v : v + (p - centre_of(c.x(), c.y())).norm();
}

}  // namespace insightmap::spatial
