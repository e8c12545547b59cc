// Navigation: grid Dijkstra against a brute-force shortest-path reference, navigable grid of an
// analytic room, collision and sliding, step limit, and the expert on 200 generated episodes.
#include "insightmap/spatial/episode.hpp"
#include "insightmap/spatial/expert.hpp"
#include "insightmap/spatial/navgrid.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/spatial/simulator.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <optional>
#include <random>

namespace sp = insightmap::spatial;

namespace {
constexpr float kPi = 3.14159265358979f;

// Bellman-Ford over every allowed move until nothing changes: slow and obviously correct.
std::vector<double> brute_force(int W, int H, const std::vector<std::uint8_t>& nav, int gx, int gy) {
  const double inf = 1e300;
  std::vector<double> d(nav.size(), inf);
  auto ok = [&](int x, int y) { return x >= 0 && y >= 0 && x < W && y < H && nav[y * W + x]; };
  if (!ok(gx, gy)) return d;
  d[gy * W + gx] = 0;
  for (bool changed = true; changed;) {
    changed = false;
    for (int y = 0; y < H; ++y) {
      for (int x = 0; x < W; ++x) {
        if (!ok(x, y)) continue;
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            if ((dx == 0 && dy == 0) || !ok(x + dx, y + dy)) continue;
            if (dx != 0 && dy != 0 && (!ok(x + dx, y) || !ok(x, y + dy))) continue;  // no corner cutting
            const double c = d[(y + dy) * W + x + dx] + std::sqrt(static_cast<double>(dx * dx + dy * dy));
            if (c < d[y * W + x] - 1e-12) { d[y * W + x] = c; changed = true; }
          }
        }
      }
    }
  }
  return d;
}

// A closed 6 m x 4 m room (walls 0.1 m thick, 2.5 m high) with a 1 m x 1 m pillar at (3, 2).
sp::Scene room_scene(bool pillar = true) {
  sp::Scene s;
  s.id = "room";
  const sp::Rgb8 c{200, 200, 200};
  sp::append_horizontal_quad(s, {-0.1f, -0.1f}, {6.1f, 4.1f}, 0.0f, true, c, 0);
  sp::append_box(s, {-0.1f, -0.1f, 0}, {0, 4.1f, 2.5f}, c, 0);
  sp::append_box(s, {6, -0.1f, 0}, {6.1f, 4.1f, 2.5f}, c, 0);
  sp::append_box(s, {0, -0.1f, 0}, {6, 0, 2.5f}, c, 0);
  sp::append_box(s, {0, 4, 0}, {6, 4.1f, 2.5f}, c, 0);
  if (pillar) sp::append_box(s, {2.5f, 1.5f, 0}, {3.5f, 2.5f, 2.5f}, c, 0);
  s.floors.push_back({0.0f, 2.5f});
  return s;
}
}  // namespace

TEST(Geodesic, DijkstraEqualsBruteForceOnRandomGrids) {
  std::mt19937 rng(3);
  for (int trial = 0; trial < 30; ++trial) {
    const int W = 5 + static_cast<int>(rng() % 12), H = 5 + static_cast<int>(rng() % 10);
    std::vector<std::uint8_t> nav(static_cast<std::size_t>(W * H));
    for (auto& v : nav) v = (rng() % 100) < 72 ? 1 : 0;
    const int gx = static_cast<int>(rng() % W), gy = static_cast<int>(rng() % H);
    nav[static_cast<std::size_t>(gy * W + gx)] = 1;
    const auto fast = sp::grid_dijkstra(W, H, nav, gx, gy);
    const auto ref = brute_force(W, H, nav, gx, gy);
    for (std::size_t i = 0; i < nav.size(); ++i) {
      if (ref[i] > 1e299) { ASSERT_EQ(fast[i], sp::kUnreachable) << "trial " << trial << " cell " << i; }
      else { ASSERT_NEAR(fast[i], ref[i], 1e-4) << "trial " << trial << " cell " << i; }
    }
  }
}

TEST(Geodesic, PointToPointOnExplicitGrid) {
  // A 10 x 5 corridor with a wall at x = 5 open only at the top row.
  const int W = 10, H = 5;
  std::vector<std::uint8_t> nav(W * H, 1);
  for (int y = 0; y < H - 1; ++y) nav[y * W + 5] = 0;
  const sp::NavGrid g(W, H, 0.1f, {0, 0}, 0.0f, nav);
  const Eigen::Vector2f a = g.centre_of(2, 0), b = g.centre_of(8, 0);
  // Up 4 cells, diagonals are blocked around the wall end: 4 + 6 + 4 steps minus 2 diagonals.
  const auto ref = brute_force(W, H, nav, 8, 0);
  EXPECT_NEAR(g.geodesic_distance(a, b), 0.1 * ref[0 * W + 2], 1e-5);
  EXPECT_GT(g.geodesic_distance(a, b), (b - a).norm() + 0.5f);
  const auto path = g.shortest_path(a, b);
  ASSERT_FALSE(path.empty());
  EXPECT_NEAR((path.front() - a).norm(), 0.0f, 1e-6f);
  EXPECT_NEAR((path.back() - b).norm(), 0.0f, 1e-6f);
  for (const auto& p : path) EXPECT_TRUE(g.navigable_at(p));
  std::vector<std::uint8_t> cut = nav;
  cut[(H - 1) * W + 5] = 0;
  const sp::NavGrid g2(W, H, 0.1f, {0, 0}, 0.0f, cut);
  EXPECT_EQ(g2.geodesic_distance(a, b), sp::kUnreachable);
  EXPECT_TRUE(g2.shortest_path(a, b).empty());
}

TEST(NavGrid, RoomWithPillarRespectsAgentRadius) {
  const sp::Scene s = room_scene();
  sp::NavGridConfig c;
  c.cell_size = 0.05f;
  c.agent_radius = 0.2f;
  const sp::NavGrid g(s, c);
  EXPECT_TRUE(g.navigable_at({1.0f, 1.0f}));
  EXPECT_TRUE(g.navigable_at({0.3f, 2.0f}));      // 0.3 m from the wall > radius
  EXPECT_FALSE(g.navigable_at({0.1f, 2.0f}));     // closer than the radius
  EXPECT_FALSE(g.navigable_at({3.0f, 2.0f}));     // inside the pillar
  EXPECT_FALSE(g.navigable_at({2.38f, 2.0f}));    // 0.12 m from the pillar
  EXPECT_TRUE(g.navigable_at({2.2f, 2.0f}));      // 0.3 m from the pillar
  EXPECT_FALSE(g.navigable_at({-1.0f, 2.0f}));    // outside: no floor
  int ncomp = 0;
  g.components(&ncomp);
  EXPECT_EQ(ncomp, 1);
  // Free area for an effective radius r: room shrunk by r minus the pillar grown by r (rounded
  // corners). Rasterisation marks every cell a face touches, so r lies in [radius, radius + cell].
  auto free_area = [](float r) { return (6 - 2 * r) * (4 - 2 * r) - ((1 + 2 * r) * (1 + 2 * r) - (4 - kPi) * r * r); };
  const float area = static_cast<float>(g.num_navigable()) * c.cell_size * c.cell_size;
  EXPECT_LE(area, free_area(c.agent_radius));
  EXPECT_GE(area, free_area(c.agent_radius + c.cell_size));
  // Around the pillar the geodesic is longer than the straight line, and at most the octile bound.
  const float d = g.geodesic_distance({1.5f, 2.0f}, {4.5f, 2.0f});
  EXPECT_GT(d, 3.0f + 0.2f);
  EXPECT_LT(d, 1.0824f * (2 * std::hypot(1.5f, 0.7f)) + 0.2f);
  // Unobstructed: within the octile metric's 8 % of the Euclidean distance.
  const float e = g.geodesic_distance({0.5f, 0.5f}, {5.5f, 0.8f});
  EXPECT_GE(e, std::hypot(5.0f, 0.3f) - 0.08f);
  EXPECT_LE(e, 1.0824f * std::hypot(5.0f, 0.3f) + 0.08f);
}

TEST(Simulator, CollisionStopsAtWallAndSlidesAlongIt) {
  const sp::Scene s = room_scene(false);
  sp::SimulatorConfig c;
  c.render = false;
  c.nav.cell_size = 0.05f;
  c.nav.agent_radius = 0.2f;
  sp::Simulator sim(s, c);
  // Head-on into the east wall (x = 6): moves freely, then collides and stays at ~radius.
  sim.reset({{5.0f, 2.0f, 0.0f}, 0.0f});
  auto r = sim.step(sp::Action::move_forward);
  EXPECT_FALSE(r.collided);
  EXPECT_NEAR(sim.state().position.x(), 5.25f, 1e-4f);
  for (int i = 0; i < 6; ++i) r = sim.step(sp::Action::move_forward);
  EXPECT_TRUE(r.collided);
  EXPECT_LT(sim.state().position.x(), 6.0f - 0.2f);
  EXPECT_GT(sim.state().position.x(), 6.0f - 0.2f - 0.1f);
  EXPECT_NEAR(sim.state().position.y(), 2.0f, 0.05f);  // head-on: no sliding sideways
  const float x_stop = sim.state().position.x();
  // Turn 45 deg left (3 x 15 deg) and push into the wall: slides north along it.
  for (int i = 0; i < 3; ++i) sim.step(sp::Action::turn_left);
  EXPECT_NEAR(sim.state().yaw, kPi / 4, 1e-5f);
  const float y0 = sim.state().position.y();
  r = sim.step(sp::Action::move_forward);
  EXPECT_TRUE(r.collided);
  EXPECT_GT(sim.state().position.y() - y0, 0.12f);            // most of 0.25 * sin(45 deg) = 0.177
  EXPECT_LE(sim.state().position.y() - y0, 0.25f + 1e-4f);
  EXPECT_NEAR(sim.state().position.x(), x_stop, 0.06f);
  EXPECT_TRUE(sim.navgrid().navigable_at(sim.state().position.head<2>()));
  // Turning changes only the heading, by exactly 15 deg.
  const Eigen::Vector3f p = sim.state().position;
  sim.step(sp::Action::turn_right);
  EXPECT_NEAR(sim.state().yaw, kPi / 4 - kPi / 12, 1e-5f);
  EXPECT_EQ(sim.state().position, p);
  EXPECT_EQ(sim.trajectory().size(), static_cast<std::size_t>(sim.steps() + 1));
}

TEST(Simulator, StepLimitStopAndObservations) {
  const sp::Scene s = room_scene();
  sp::SimulatorConfig c;
  c.max_steps = 5;
  c.image_width = 32;
  c.image_height = 24;
  sp::Simulator sim(s, c);
  auto r = sim.reset({{1.0f, 1.0f, 0.0f}, 0.3f});
  EXPECT_EQ(r.observation.depth.cols, 32);
  EXPECT_EQ(r.observation.depth.rows, 24);
  EXPECT_NEAR(r.observation.T_world_cam.translation().z(), c.camera_height, 1e-6f);
  for (int i = 0; i < 4; ++i) EXPECT_FALSE(sim.step(sp::Action::turn_left).done);
  r = sim.step(sp::Action::turn_left);
  EXPECT_TRUE(r.done);
  EXPECT_EQ(r.steps, 5);
  EXPECT_THROW(sim.step(sp::Action::move_forward), std::logic_error);
  sim.reset({{1.0f, 1.0f, 0.0f}, 0.0f});
  EXPECT_TRUE(sim.step(sp::Action::stop).done);
  // A start inside the pillar is snapped to the nearest navigable cell; far outside throws.
  sim.reset({{3.0f, 2.0f, 0.0f}, 0.0f});
  EXPECT_TRUE(sim.navgrid().navigable_at(sim.state().position.head<2>()));
  EXPECT_THROW(sim.reset({{30.0f, 2.0f, 0.0f}, 0.0f}), std::invalid_argument);
}

class ExpertKinds : public ::testing::TestWithParam<sp::ExpertKind> {};

TEST_P(ExpertKinds, ReachesTheGoalInAll200GeneratedEpisodes) {
  const sp::ExpertConfig ec = GetParam() == sp::ExpertKind::legacy ? sp::ExpertConfig::legacy() : sp::ExpertConfig{};
  sp::SimulatorConfig c;
  c.render = false;
  c.max_steps = 500;
  int episodes = 0, steps_total = 0, turns = 0, reversals = 0;
  for (std::uint64_t seed = 0; seed < 10; ++seed) {
    const sp::Scene scene = sp::generate_apartment(seed);
    sp::Simulator sim(scene, c);
    const auto eps = sp::generate_episodes(scene, sim.navgrid(), sp::split_of_seed(seed), 0, 20);
    ASSERT_EQ(eps.size(), 20u);
    for (const auto& ep : eps) {
      SCOPED_TRACE(ep.episode_id);
      const sp::ShortestPathExpert expert(sim.navgrid(), ep.goals[0].position.head<2>(), ep.goals[0].radius, ec);
      sim.reset({ep.start_position, ep.start_yaw});
      int forward = 0;
      sp::Action a = sp::Action::stop, last_turn = sp::Action::stop;
      while (!sim.done()) {
        a = expert.next_action(sim.state().position.head<2>(), sim.state().yaw);
        forward += a == sp::Action::move_forward;
        if (a == sp::Action::turn_left || a == sp::Action::turn_right) {
          ++turns;
          reversals += last_turn != sp::Action::stop && a != last_turn;
          last_turn = a;
        }
        sim.step(a);
      }
      EXPECT_EQ(a, sp::Action::stop) << "ran out of steps";
      const float left = expert.distance_to_goal(sim.state().position.head<2>());
      EXPECT_LE(left, expert.stop_distance()) << "stopped " << left << " m from the goal";
      if (ec.kind == sp::ExpertKind::sight) {
        EXPECT_TRUE(expert.goal_in_view(sim.state().position.head<2>(), sim.state().yaw)) << "stopped facing away";
      }
      EXPECT_LE(left, ep.goals[0].radius);
      // Near-shortest: forward moves cover at most 25 % more than the geodesic distance (+1 m).
      EXPECT_LE(forward * c.forward_step, 1.25f * ep.geodesic_distance + 1.0f);
      ++episodes;
      steps_total += sim.steps();
    }
  }
  EXPECT_EQ(episodes, 200);
  RecordProperty("mean_steps", steps_total / episodes);
  // A reversal is a turn whose direction differs from the previous turn's in the episode. The
  // sight expert's dead band and deterministic turn-around keep them rare (issue 17's gate: < 10 %).
  const double reversal_share = turns ? static_cast<double>(reversals) / turns : 0.0;
  RecordProperty("turn_reversal_share", std::to_string(reversal_share));
  if (ec.kind == sp::ExpertKind::sight) {
    EXPECT_LT(reversal_share, 0.10) << reversals << " of " << turns << " turns";
  }
}

INSTANTIATE_TEST_SUITE_P(Expert, ExpertKinds, ::testing::Values(sp::ExpertKind::sight, sp::ExpertKind::legacy),
                         [](const ::testing::TestParamInfo<sp::ExpertKind>& p) {
                           return std::string(sp::expert_kind_name(p.param));
                         });

TEST(Expert, SightExpertTurnsToFaceTheGoalBeforeStopping) {
  const sp::Scene scene = sp::generate_apartment(3);
  sp::SimulatorConfig c;
  c.render = false;
  sp::Simulator sim(scene, c);
  const auto eps = sp::generate_episodes(scene, sim.navgrid(), sp::Split::train, 0, 5);
  ASSERT_FALSE(eps.empty());
  const Eigen::Vector2f goal = eps[0].goals[0].position.head<2>();
  const sp::ShortestPathExpert expert(sim.navgrid(), goal, 3.0f);
  // Stand 0.8 m from the goal on a free side of it, facing straight away from it.
  std::optional<Eigen::Vector2f> stand;
  for (int k = 0; k < 8 && !stand; ++k) {
    const float t = static_cast<float>(k) * 3.14159265f / 4.0f;
    const Eigen::Vector2f p = goal + 0.8f * Eigen::Vector2f(std::cos(t), std::sin(t));
    if (sim.navgrid().navigable_at(p) && expert.distance_to_goal(p) <= 1.0f) stand = p;
  }
  ASSERT_TRUE(stand.has_value()) << "no free cell 0.8 m around the goal";
  const Eigen::Vector2f to = goal - *stand;
  float yaw = std::atan2(to.y(), to.x()) + 3.14159265f;
  EXPECT_FALSE(expert.goal_in_view(*stand, yaw));
  int turns = 0;
  sp::Action a = expert.next_action(*stand, yaw);
  sp::Action first = a;
  while (a == sp::Action::turn_left || a == sp::Action::turn_right) {
    EXPECT_EQ(a, first) << "changed turn direction";
    yaw += (a == sp::Action::turn_left ? 1.0f : -1.0f) * c.turn_angle;
    ++turns;
    ASSERT_LE(turns, 12) << "turned more than 180 degrees";
    a = expert.next_action(*stand, yaw);
  }
  // Facing away exactly is the turn-around tie: always resolved to the left.
  EXPECT_EQ(first, sp::Action::turn_left);
  EXPECT_GE(turns, 10);  // 180 deg less the 30 deg face tolerance, in 15 deg turns
  EXPECT_EQ(a, sp::Action::stop);
  EXPECT_TRUE(expert.goal_in_view(*stand, yaw));
}

TEST(Expert, KindsParseAndBadSettingsAreNamed) {
  EXPECT_EQ(sp::parse_expert_kind("legacy"), sp::ExpertKind::legacy);
  EXPECT_EQ(sp::parse_expert_kind("sight"), sp::ExpertKind::sight);
  EXPECT_THROW(sp::parse_expert_kind("oracle"), std::invalid_argument);
  sp::ExpertConfig ec;
  ec.dead_band = -0.1f;
  try {
    ec.validate();
    FAIL() << "negative dead band accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("dead_band"), std::string::npos) << e.what();
  }
}

TEST(Expert, RunExpertMatchesTheManualLoopAndReplays) {
  const sp::Scene scene = sp::generate_apartment(12);
  sp::SimulatorConfig c;
  c.render = false;
  sp::Simulator sim(scene, c);
  const auto eps = sp::generate_episodes(scene, sim.navgrid(), sp::Split::train, 3, 3);
  for (const auto& ep : eps) {
    const auto roll = sp::run_expert(sim, ep);
    EXPECT_TRUE(roll.success) << ep.episode_id << " " << roll.final_distance;
    ASSERT_EQ(roll.trajectory.size(), roll.actions.size() + 1);
    // Replaying the actions reproduces the trajectory exactly (the simulator is deterministic).
    sim.reset_episode(ep);
    for (std::size_t i = 0; i < roll.actions.size(); ++i) {
      sim.step(roll.actions[i]);
      ASSERT_EQ(sim.state().position, roll.trajectory[i + 1].position) << i;
      ASSERT_EQ(sim.state().yaw, roll.trajectory[i + 1].yaw) << i;
    }
  }
}
