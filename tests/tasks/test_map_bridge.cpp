// The map bridge: maps rendered through it carry exactly the labels the prompt names, the
// ablation variants differ, and the grounding target box is in m* but never in the input map.
#include "insightmap/tasks/map_bridge.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cmath>

namespace it = insightmap::tasks;
namespace sp = insightmap::spatial;

namespace {

struct World {
  sp::MapStyle style;
  sp::MapFrame frame;
  sp::TopDownMap geometry;
  World() {
    style.size_px = 128;
    frame = sp::scene_map_frame({0.0f, 0.0f}, {8.0f, 8.0f}, style);
    geometry.query = sp::top_down_query_for(frame, 0.0f, 0.1f, style);
    const std::size_t n = static_cast<std::size_t>(geometry.query.rows) * geometry.query.cols;
    geometry.state.assign(n, sp::CellState::kFree);
    geometry.top_z.assign(n, NAN);
    geometry.top_rgb.assign(n, {200, 200, 200});
  }
};

std::vector<it::LabelledView> views() {
  std::vector<it::LabelledView> v;
  for (int i = 1; i <= 3; ++i) {
    v.push_back({cv::Mat(32, 32, CV_8UC3, cv::Scalar(10 * i, 0, 0)), i, Eigen::Vector3f(2.0f * i, 4.0f, 1.25f), 0.0f});
  }
  return v;
}

int count_colour(const cv::Mat& rgb, const sp::Rgb8& c) {
  int n = 0;
  for (int r = 0; r < rgb.rows; ++r) {
    for (int col = 0; col < rgb.cols; ++col) {
      const auto p = rgb.at<cv::Vec3b>(r, col);
      n += p[0] == c[0] && p[1] == c[1] && p[2] == c[2];
    }
  }
  return n;
}

bool differ(const cv::Mat& a, const cv::Mat& b) { return cv::norm(a, b, cv::NORM_L1) > 0.0; }

}  // namespace

TEST(MapBridge, DrawnLabelsAreTheSpecsAndTheLayoutAcceptsThem) {
  World w;
  const auto v = views();
  it::TaskConfig cfg;
  const auto full = it::render_task_map(w.geometry, w.frame, it::map_spec(v, it::MapVariant::full), {}, std::nullopt,
                                        std::nullopt, w.style);
  EXPECT_EQ(full.drawn_labels, (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(full.variant, it::MapVariant::full);
  EXPECT_EQ(full.rgb.type(), CV_8UC3);
  EXPECT_NO_THROW(it::layout_qa({{v, full}, "where is the bed?"}, std::nullopt, cfg));

  const auto unnumbered = it::render_task_map(w.geometry, w.frame, it::map_spec(v, it::MapVariant::unnumbered), {},
                                              std::nullopt, std::nullopt, w.style);
  const auto blank = it::render_task_map(w.geometry, w.frame, it::map_spec(v, it::MapVariant::blank), {}, std::nullopt,
                                         std::nullopt, w.style);
  EXPECT_TRUE(unnumbered.drawn_labels.empty());
  EXPECT_TRUE(blank.drawn_labels.empty());
  EXPECT_TRUE(differ(full.rgb, unnumbered.rgb));  // the numbers
  EXPECT_TRUE(differ(unnumbered.rgb, blank.rgb));  // the location dots
  // The layout refuses an ablation map under a config that expects the full map.
  EXPECT_THROW(it::layout_qa({{v, unnumbered}, "where is the bed?"}, std::nullopt, cfg), std::invalid_argument);
  cfg.map_variant = it::MapVariant::unnumbered;
  EXPECT_NO_THROW(it::layout_qa({{v, unnumbered}, "where is the bed?"}, std::nullopt, cfg));
}

TEST(MapBridge, TargetBoxOnlyInTheTargetMap) {
  World w;
  const auto v = views();
  const auto spec = it::map_spec(v, it::MapVariant::full);
  const it::WorldBox box{{3.0f, 1.0f, 0.0f}, {4.5f, 2.0f, 0.8f}};
  const auto input = it::render_task_map(w.geometry, w.frame, spec, {}, std::nullopt, std::nullopt, w.style);
  const auto target = it::render_task_map(w.geometry, w.frame, spec, {}, std::nullopt, box, w.style);
  EXPECT_EQ(count_colour(input.rgb, w.style.target), 0);
  EXPECT_GT(count_colour(target.rgb, w.style.target), 0);

  it::TaskConfig cfg;
  cfg.map_vae = {128, 128};
  it::GroundingTarget t;
  t.box = it::world_box_to_camera(box, Eigen::Isometry3f::Identity(), 2);
  t.target_map = target.rgb;
  const auto ctx = it::layout_grounding({{v, input}, "the small table"}, t, cfg);
  for (std::size_t i = 0; i < ctx.target_begin; ++i) {
    if (ctx.segments[i].role == it::SegmentRole::map) {
      EXPECT_EQ(count_colour(ctx.segments[i].image, w.style.target), 0) << "target box leaked into input map";
    }
  }
  EXPECT_GT(count_colour(ctx.segments.back().image, w.style.target), 0);
}

TEST(MapBridge, OverlayCarriesMarkersTrajectoryAgentAndTarget) {
  const auto v = views();
  const auto o = it::map_overlay(it::map_spec(v, it::MapVariant::full), {{0, 0}, {1, 1}}, sp::Pose2{1, 1, 0.5f},
                                 it::WorldBox{{0, 0, 0}, {2, 1, 1}});
  ASSERT_EQ(o.locations.size(), 3u);
  EXPECT_EQ(o.labels, (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(o.locations[1], Eigen::Vector2f(4.0f, 4.0f));
  EXPECT_EQ(o.trajectory.size(), 2u);
  ASSERT_TRUE(o.agent && o.target);
  EXPECT_EQ(o.target->centre, Eigen::Vector3f(1.0f, 0.5f, 0.5f));
  EXPECT_EQ(o.target->size, Eigen::Vector3f(2.0f, 1.0f, 1.0f));
}

TEST(MapBridge, GoalVariantNeedsAndDrawsTheGoal) {
  // The diagnostic variant: labels as full, the goal disc only when the spec carries a goal, and a
  // navigation map without the goal refused (a server never knows it) naming the variant.
  World w;
  const auto v = views();
  it::MapSpec spec = it::map_spec(v, it::MapVariant::goal);
  EXPECT_EQ(it::drawn_labels(spec), (std::vector<int>{1, 2, 3}));
  EXPECT_FALSE(it::map_overlay(spec).goal);
  const auto no_goal = it::render_task_map(w.geometry, w.frame, spec, {}, std::nullopt, std::nullopt, w.style);
  EXPECT_EQ(count_colour(no_goal.rgb, w.style.goal), 0);
  spec.goal_world = Eigen::Vector3f(6.0f, 2.0f, 0.0f);
  const auto goal = it::render_task_map(w.geometry, w.frame, spec, {}, std::nullopt, std::nullopt, w.style);
  EXPECT_GT(count_colour(goal.rgb, w.style.goal), 20);
  const Eigen::Vector2f gp = w.frame.to_pixel({6.0f, 2.0f});
  const auto at = goal.rgb.at<cv::Vec3b>(static_cast<int>(gp.y()), static_cast<int>(gp.x()));
  EXPECT_EQ(at, cv::Vec3b(w.style.goal[0], w.style.goal[1], w.style.goal[2]));
  EXPECT_EQ(goal.drawn_labels, (std::vector<int>{1, 2, 3}));
  EXPECT_FALSE(it::map_overlay(it::map_spec(v, it::MapVariant::full)).goal);  // full never draws it
  it::MapSpec full_with_goal = it::map_spec(v, it::MapVariant::full);
  full_with_goal.goal_world = spec.goal_world;
  EXPECT_FALSE(it::map_overlay(full_with_goal).goal);
  // The layout takes a goal map under map_variant goal only.
  it::TaskConfig cfg;
  EXPECT_THROW(it::layout_qa({{v, goal}, "where is the bed?"}, std::nullopt, cfg), std::invalid_argument);
  cfg.map_variant = it::MapVariant::goal;
  EXPECT_NO_THROW(it::layout_qa({{v, goal}, "where is the bed?"}, std::nullopt, cfg));
  EXPECT_EQ(it::parse_map_variant("goal"), it::MapVariant::goal);
  EXPECT_STREQ(it::map_variant_name(it::MapVariant::goal), "goal");
  // Navigation: an empty TSDF is enough to exercise the check.
  const sp::Tsdf tsdf(sp::TsdfConfig{});
  sp::MapStyle nav;
  nav.size_px = 112;
  it::MapSpec nav_spec = it::map_spec(v, it::MapVariant::goal);
  try {
    it::render_navigation_map(tsdf, sp::Pose2{4.0f, 4.0f, 0.0f}, 0.0f, {}, nav_spec, nav);
    FAIL() << "a goal navigation map without a goal was drawn";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'goal'"), std::string::npos) << e.what();
  }
  nav_spec.goal_world = Eigen::Vector3f(6.0f, 4.0f, 0.0f);  // 2 m ahead: 14 px above the agent at 112 px
  const auto m = it::render_navigation_map(tsdf, sp::Pose2{4.0f, 4.0f, 0.0f}, 0.0f, {}, nav_spec, nav);
  ASSERT_EQ(m.rgb.rows, 112);
  EXPECT_EQ(m.rgb.at<cv::Vec3b>(56 - 14, 56), cv::Vec3b(nav.goal[0], nav.goal[1], nav.goal[2]));
}
