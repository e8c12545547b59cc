#pragma once
// Navigable grid and geodesic distances on one floor.
//
// A cell (ix, iy) covers world x in [origin.x + ix*cell, origin.x + (ix+1)*cell) and likewise y;
// its centre is origin + (i + 0.5) * cell. A cell is navigable iff
//  * a downward ray from floor_z + max_climb finds a walking surface within max_climb of floor_z,
//  * no geometry lies in the agent's body band (floor_z + max_climb .. floor_z + agent_height)
//    within agent_radius of the cell centre (obstacle cells dilated by the radius). Obstacles are
//    the band's triangles rasterised, plus cells inside closed solids (an upward ray from the band
//    meets a face from behind; meshes must have outward-facing counter-clockwise triangles for
//    this part, open meshes such as ScanNet's are handled by the rasterisation alone). Every cell
//    a clipped triangle touches is marked, so obstacles are conservative by up to one cell.
// Geodesic distance: exact single-source Dijkstra on the 8-connected grid with Euclidean step
// costs (cell, sqrt(2) * cell); a diagonal step is allowed only when both orthogonal neighbours are
// navigable (no corner cutting). It therefore over-estimates the continuous geodesic by at most
// ~8 % (the octile metric), and equals the reference brute-force shortest path on the grid.

#include "insightmap/spatial/scene.hpp"

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <optional>
#include <vector>

namespace insightmap::spatial {

class RayCaster;

struct NavGridConfig {
  float cell_size = 0.05f;     // metres
  float agent_radius = 0.18f;  // metres
  float agent_height = 1.5f;   // metres
  float max_climb = 0.2f;      // metres: surfaces this low are walkable / stepped over
  int floor = 0;               // Scene::floors index
  float margin = 0.25f;        // extra border around the scene bounds, metres
  // Mark cells inside closed solids (needs outward-facing closed meshes, as generated scenes
  // have). Turn off for open scanned meshes (ScanNet), where an upward-facing surface above the
  // body band would otherwise block the cells below it.
  bool solid_interiors = true;
  void validate() const;       // throws std::invalid_argument naming the bad field
};

inline constexpr float kUnreachable = std::numeric_limits<float>::infinity();

class NavGrid {
 public:
  // Builds the grid from the scene's geometry (uses its own RayCaster if none is given).
  NavGrid(const Scene& scene, const NavGridConfig& config = {});
  NavGrid(const Scene& scene, const RayCaster& caster, const NavGridConfig& config = {});
  // A grid from an explicit mask (row-major, iy * width + ix; nonzero = navigable), for tests.
  NavGrid(int width, int height, float cell_size, Eigen::Vector2f origin, float floor_z,
          std::vector<std::uint8_t> navigable);

  int width() const { return width_; }
  int height() const { return height_; }
  float cell_size() const { return cell_; }
  Eigen::Vector2f origin() const { return origin_; }  // world xy of cell (0,0)'s lower corner
  float floor_z() const { return floor_z_; }
  const NavGridConfig& config() const { return config_; }

  bool in_bounds(int ix, int iy) const { return ix >= 0 && iy >= 0 && ix < width_ && iy < height_; }
  bool navigable(int ix, int iy) const { return in_bounds(ix, iy) && nav_[index(ix, iy)] != 0; }
  // Cell containing the world point (x, y); may be out of bounds.
  Eigen::Vector2i cell_of(const Eigen::Vector2f& p_xy) const;
  Eigen::Vector2f centre_of(int ix, int iy) const;
  bool navigable_at(const Eigen::Vector2f& p_xy) const;
  // Navigable cell centre nearest to p_xy (breadth-first over rings), nullopt if the grid has none.
  std::optional<Eigen::Vector2f> snap(const Eigen::Vector2f& p_xy) const;
  // Clearance: distance (metres) from the cell centre to the nearest non-navigable cell centre.
  float clearance_at(const Eigen::Vector2f& p_xy) const;
  // Connected components (8-connectivity, same rule as Dijkstra); label per cell, -1 = blocked.
  std::vector<int> components(int* count = nullptr) const;
  int num_navigable() const;
  const std::vector<std::uint8_t>& mask() const { return nav_; }
  std::size_t index(int ix, int iy) const { return static_cast<std::size_t>(iy) * width_ + ix; }

  // Geodesic distance (metres) from the goal cell to every cell (kUnreachable where unreachable).
  // Throws std::invalid_argument if goal_xy does not snap to a navigable cell within 1 m.
  std::vector<float> distance_field(const Eigen::Vector2f& goal_xy) const;
  // A steering field: Dijkstra where a step into a cell costs its length times
  // 1 + weight * max(0, 1 - clearance / clearance_ref), so its downhill path keeps clear of
  // obstacles where the space allows (corridor centres, door middles) instead of hugging them.
  // Not a distance (use distance_field for metres); same reachability as distance_field.
  std::vector<float> steering_field(const Eigen::Vector2f& goal_xy, float clearance_ref, float weight) const;
  // Point-to-point geodesic distance (both ends snapped to the nearest navigable cell;
  // kUnreachable if disconnected). Adds the Euclidean snapping offsets.
  float geodesic_distance(const Eigen::Vector2f& a_xy, const Eigen::Vector2f& b_xy) const;
  // Shortest grid path a -> b as world xy cell centres (empty if unreachable).
  std::vector<Eigen::Vector2f> shortest_path(const Eigen::Vector2f& a_xy, const Eigen::Vector2f& b_xy) const;
  // Bilinear sample of a distance field at a world point (kUnreachable if any corner is).
  float sample(const std::vector<float>& field, const Eigen::Vector2f& p_xy) const;

 private:
  void build(const Scene& scene, const RayCaster& caster);
  void compute_clearance();
  NavGridConfig config_;
  int width_ = 0, height_ = 0;
  float cell_ = 0.05f;
  Eigen::Vector2f origin_ = Eigen::Vector2f::Zero();
  float floor_z_ = 0.0f;
  std::vector<std::uint8_t> nav_;
  std::vector<float> clearance_;
};

// Dijkstra over an arbitrary 8-connected mask (the algorithm behind distance_field); exposed so the
// tests can compare it to a brute-force reference. Returns distances in cells (1, sqrt 2 steps).
// `cell_cost` (optional, one per cell, >= 1) multiplies the length of every step into that cell.
std::vector<float> grid_dijkstra(int width, int height, const std::vector<std::uint8_t>& navigable,
                                 int goal_ix, int goal_iy, const std::vector<float>* cell_cost = nullptr);

}  // namespace insightmap::spatial
