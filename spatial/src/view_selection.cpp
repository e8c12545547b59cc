#include "insightmap/spatial/view_selection.hpp"

#include "insightmap/foundation/parallel.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <string>

namespace insightmap::spatial {

namespace {
constexpr float kPi = 3.14159265358979f;
}

void CandidateConfig::validate() const {
  if (!(spacing > 0.0f)) throw std::invalid_argument("candidate spacing " + std::to_string(spacing) + " m must be > 0");
  if (yaws <= 0 || yaws > 360) throw std::invalid_argument("candidate yaws " + std::to_string(yaws) + " must be in 1..360");
  if (!(camera_height > 0.0f)) throw std::invalid_argument("candidate camera_height must be > 0");
  if (!(min_clearance >= 0.0f)) throw std::invalid_argument("candidate min_clearance must be >= 0");
}

void CoverageConfig::validate() const {
  if (surface_points <= 0) throw std::invalid_argument("coverage surface_points " + std::to_string(surface_points) + " must be > 0");
  if (!(max_range > 0.0f)) throw std::invalid_argument("coverage max_range must be > 0");
}

std::vector<CandidateView> candidate_views(const NavGrid& grid, const CandidateConfig& cfg) {
  cfg.validate();
  const int step = std::max(1, static_cast<int>(std::lround(cfg.spacing / grid.cell_size())));
  std::vector<CandidateView> out;
  for (int j = step / 2; j < grid.height(); j += step) {
    for (int i = step / 2; i < grid.width(); i += step) {
      if (!grid.navigable(i, j)) continue;
      const Eigen::Vector2f c = grid.centre_of(i, j);
      if (grid.clearance_at(c) < cfg.min_clearance) continue;
      for (int k = 0; k < cfg.yaws; ++k) {
        CandidateView v;
        v.position = Eigen::Vector3f(c.x(), c.y(), grid.floor_z());
        v.yaw = wrap_angle(2.0f * kPi * static_cast<float>(k) / static_cast<float>(cfg.yaws));
        v.T_world_cam = T_world_cam_from_pose(v.position, v.yaw, cfg.camera_height, cfg.pitch);
        out.push_back(v);
      }
    }
  }
  return out;
}

CoverageTable compute_coverage(const RayCaster& caster, const std::vector<CandidateView>& views,
                               const CameraIntrinsics& k, const CoverageConfig& cfg) {
  cfg.validate();
  k.validate();
  const Scene& s = caster.scene();
  CoverageTable table;
  // Area-weighted sampling: cumulative triangle areas, then inverse-CDF draws.
  std::vector<double> cdf;
  std::vector<int> tri_ids;
  double total = 0.0;
  const float ceiling_z = s.floors.empty() ? s.bounds().max().z() - 0.3f : s.floors[0].z + 1.6f;
  for (std::size_t t = 0; t < s.triangles.size(); ++t) {
    const auto& tri = s.triangles[t];
    const Eigen::Vector3f a = s.vertices[tri[0]], b = s.vertices[tri[1]], c = s.vertices[tri[2]];
    const Eigen::Vector3f n = (b - a).cross(c - a);
    const double area = 0.5 * n.norm();
    if (area <= 0) continue;
    if (cfg.skip_ceiling && n.z() < -0.9f * n.norm() && std::min({a.z(), b.z(), c.z()}) > ceiling_z) continue;
    total += area;
    cdf.push_back(total);
    tri_ids.push_back(static_cast<int>(t));
  }
  if (cdf.empty()) throw std::runtime_error("compute_coverage: scene '" + s.id + "' has no surface");
  std::mt19937_64 rng(cfg.seed);
  auto u01 = [&] { return static_cast<double>(rng() >> 11) * (1.0 / 9007199254740992.0); };
  table.points.reserve(static_cast<std::size_t>(cfg.surface_points));
  for (int i = 0; i < cfg.surface_points; ++i) {
    const double r = u01() * total;
    const std::size_t idx = static_cast<std::size_t>(std::lower_bound(cdf.begin(), cdf.end(), r) - cdf.begin());
    const auto& tri = s.triangles[static_cast<std::size_t>(tri_ids[std::min(idx, tri_ids.size() - 1)])];
    float u = static_cast<float>(u01()), v = static_cast<float>(u01());
    if (u + v > 1.0f) { u = 1.0f - u; v = 1.0f - v; }
    table.points.push_back(s.vertices[tri[0]] + u * (s.vertices[tri[1]] - s.vertices[tri[0]]) +
                           v * (s.vertices[tri[2]] - s.vertices[tri[0]]));
  }
  table.seen.resize(views.size());
  // Each call fills only seen[v] of its own view.
  foundation::parallel_for(foundation::resolve_threads(0), views.size(), [&](std::size_t v, int) {
    const Eigen::Isometry3f T_cam_world = views[v].T_world_cam.inverse();
    const Eigen::Vector3f origin = views[v].T_world_cam.translation();
    auto& seen = table.seen[v];
    for (std::size_t p = 0; p < table.points.size(); ++p) {
      const Eigen::Vector3f pc = T_cam_world * table.points[p];
      if (pc.z() < 0.05f || pc.norm() > cfg.max_range) continue;
      const Eigen::Vector2f uv = k.project(pc);
      if (uv.x() < -0.5f || uv.y() < -0.5f || uv.x() > k.width - 0.5f || uv.y() > k.height - 0.5f) continue;
      if (caster.visible(origin, table.points[p], 2e-3f)) seen.push_back(static_cast<std::uint32_t>(p));
    }
  });
  return table;
}

ViewSelection select_views(const CoverageTable& table, const std::vector<CandidateView>& views, int max_views) {
  if (table.seen.size() != views.size()) throw std::invalid_argument("select_views: coverage table and view list differ in size");
  if (max_views < 0) throw std::invalid_argument("select_views: max_views " + std::to_string(max_views) + " must be >= 0");
  ViewSelection sel;
  std::vector<std::uint8_t> covered(table.points.size(), 0);
  std::vector<std::uint8_t> used(views.size(), 0);
  std::size_t n_covered = 0;
  for (int pick = 0; pick < max_views; ++pick) {
    int best = -1;
    std::size_t best_gain = 0;
    for (std::size_t v = 0; v < views.size(); ++v) {
      if (used[v]) continue;
      std::size_t gain = 0;
      for (auto p : table.seen[v]) gain += covered[p] ? 0 : 1;
      if (gain > best_gain) { best_gain = gain; best = static_cast<int>(v); }
    }
    if (best < 0) break;  // nothing left adds coverage
    used[static_cast<std::size_t>(best)] = 1;
    for (auto p : table.seen[static_cast<std::size_t>(best)]) {
      if (!covered[p]) { covered[p] = 1; ++n_covered; }
    }
    sel.indices.push_back(best);
    sel.views.push_back(views[static_cast<std::size_t>(best)]);
    sel.camera_locations.push_back(views[static_cast<std::size_t>(best)].T_world_cam.translation());
    sel.coverage.push_back(table.points.empty() ? 0.0f : static_cast<float>(n_covered) / static_cast<float>(table.points.size()));
  }
  return sel;
}

float coverage_of(const CoverageTable& table, const std::vector<int>& idx) {
  std::vector<std::uint8_t> covered(table.points.size(), 0);
  std::size_t n = 0;
  for (int v : idx) {
    if (v < 0 || v >= static_cast<int>(table.seen.size())) throw std::out_of_range("coverage_of: view index " + std::to_string(v));
    for (auto p : table.seen[static_cast<std::size_t>(v)]) if (!covered[p]) { covered[p] = 1; ++n; }
  }
  return table.points.empty() ? 0.0f : static_cast<float>(n) / static_cast<float>(table.points.size());
}

}  // namespace insightmap::spatial
