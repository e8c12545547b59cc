// Top-down maps: heading-up geometry, variants, labels read back from pixels, golden images.
//
// Golden images live in tests/data/spatial-fusion/. After an intended change of the drawing,
// regenerate them with
//   INSIGHTMAP_REGEN_GOLDEN=1 build/bin/tests/test_fusion_map
// and look at the PNGs before committing them.
#include "insightmap/spatial/map_render.hpp"

#include "test_fusion_world.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <set>

namespace insightmap::spatial {
namespace {

const Rgb8 kFloor = {150, 120, 90};
const Rgb8 kRed = {200, 30, 30};

// A 12 m x 12 m room from (0, 0) with 0.2 m walls and a red 1 m x 1 m table at (8..9, 5..6),
// as a TopDownMap at 0.1 m cells over [-4, 16]².
TopDownMap synthetic_room() {
  TopDownMap m;
  m.query.x_min = -4.0f;
  m.query.y_min = -4.0f;
  m.query.cols = m.query.rows = 200;
  m.query.cell = 0.1f;
  const std::size_t n = 200 * 200;
  m.state.assign(n, CellState::kUnknown);
  m.top_z.assign(n, NAN);
  m.top_rgb.assign(n, {0, 0, 0});
  for (int r = 0; r < 200; ++r) {
    for (int c = 0; c < 200; ++c) {
      const float x = -4.0f + 0.1f * (static_cast<float>(c) + 0.5f), y = -4.0f + 0.1f * (static_cast<float>(r) + 0.5f);
      if (x < 0.0f || y < 0.0f || x > 12.0f || y > 12.0f) continue;
      const std::size_t i = m.index(r, c);
      const bool wall = x < 0.2f || y < 0.2f || x > 11.8f || y > 11.8f;
      const bool table = x > 8.0f && x < 9.0f && y > 5.0f && y < 6.0f;
      m.state[i] = (wall || table) ? CellState::kObstacle : CellState::kFree;
      m.top_z[i] = wall ? 1.4f : (table ? 0.75f : 0.0f);
      m.top_rgb[i] = wall ? Rgb8{220, 220, 220} : (table ? kRed : kFloor);
    }
  }
  return m;
}

bool is(const cv::Mat& img, int r, int c, const Rgb8& v) {
  const auto* p = img.ptr<std::uint8_t>(r) + 3 * c;
  return p[0] == v[0] && p[1] == v[1] && p[2] == v[2];
}

// Centroid of pixels of exactly this colour, or (-1, -1).
cv::Point2f centroid(const cv::Mat& img, const Rgb8& v, int* count = nullptr) {
  double sr = 0, sc = 0;
  int n = 0;
  for (int r = 0; r < img.rows; ++r) {
    for (int c = 0; c < img.cols; ++c) {
      if (is(img, r, c, v)) {
        sr += r;
        sc += c;
        ++n;
      }
    }
  }
  if (count) *count = n;
  return n ? cv::Point2f(static_cast<float>(sc / n), static_cast<float>(sr / n)) : cv::Point2f(-1, -1);
}

// Reads every label box back (scale-1 glyphs: box height 7, digits 3 wide with a 1-pixel gap).
std::multiset<int> read_labels(const cv::Mat& img, const MapStyle& style) {
  cv::Mat mask(img.rows, img.cols, CV_8UC1, cv::Scalar(0));
  for (int r = 0; r < img.rows; ++r) {
    for (int c = 0; c < img.cols; ++c) {
      if (is(img, r, c, style.label_bg) || is(img, r, c, style.label_fg)) mask.at<std::uint8_t>(r, c) = 255;
    }
  }
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 4);
  std::multiset<int> out;
  for (int k = 1; k < n; ++k) {
    const int x0 = stats.at<int>(k, cv::CC_STAT_LEFT), y0 = stats.at<int>(k, cv::CC_STAT_TOP);
    const int w = stats.at<int>(k, cv::CC_STAT_WIDTH), h = stats.at<int>(k, cv::CC_STAT_HEIGHT);
    if (h != 7 || (w - 1) % 4 != 0) continue;  // not a whole label box
    int value = 0;
    bool ok = true;
    for (int d = 0; d < (w - 1) / 4 && ok; ++d) {
      int match = -1;
      for (int digit = 0; digit < 10 && match < 0; ++digit) {
        bool same = true;
        for (int gr = 0; gr < 5 && same; ++gr) {
          for (int gc = 0; gc < 3 && same; ++gc) {
            const bool on = (digit_glyphs()[static_cast<std::size_t>(digit)][static_cast<std::size_t>(gr)] >> (2 - gc)) & 1;
            same = is(img, y0 + 1 + gr, x0 + 1 + 4 * d + gc, on ? style.label_fg : style.label_bg);
          }
        }
        if (same) match = digit;
      }
      if (match < 0) ok = false;
      value = value * 10 + match;
    }
    if (ok) out.insert(value);
  }
  return out;
}

void check_golden(const cv::Mat& img, const std::string& name) {
  const std::filesystem::path path = std::filesystem::path(INSIGHTMAP_TEST_DATA) / "spatial-fusion" / name;
  if (std::getenv("INSIGHTMAP_REGEN_GOLDEN") != nullptr) {
    std::filesystem::create_directories(path.parent_path());
    write_map_png(path.string(), img);
    std::printf("regenerated %s\n", path.c_str());
  }
  cv::Mat bgr = cv::imread(path.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(bgr.empty()) << "missing golden " << path << " (see the regeneration note at the top)";
  cv::Mat golden;
  cv::cvtColor(bgr, golden, cv::COLOR_BGR2RGB);
  ASSERT_EQ(golden.size(), img.size()) << name;
  cv::Mat diff;
  cv::absdiff(golden, img, diff);
  const int differing = cv::countNonZero(diff.reshape(1));
  EXPECT_EQ(differing, 0) << name << ": " << differing << " channel values differ from the golden image";
}

MapOverlay history_overlay() {
  MapOverlay o;
  o.trajectory = {{2.0f, 2.0f}, {4.0f, 2.5f}, {5.0f, 4.0f}, {6.0f, 6.0f}};
  o.locations = {{2.0f, 2.0f}, {4.0f, 2.5f}, {5.0f, 4.0f}};
  o.labels = {3, 7, 12};
  o.agent = Pose2{6.0f, 6.0f, 0.7f};
  return o;
}

TEST(FusionMap, LocalMapIsHeadingUp) {
  const TopDownMap room = synthetic_room();
  MapStyle style;
  style.size_px = 128;  // 16 m / 128 px = 0.125 m per pixel
  for (const float yaw_offset : {0.0f, 0.4f}) {
    // Whatever the heading, the agent stands 3 m behind the table, facing it.
    const float yaw = static_cast<float>(M_PI / 2.0) + yaw_offset;
    const Pose2 agent{8.5f - 3.0f * std::cos(yaw), 5.5f - 3.0f * std::sin(yaw), yaw};
    const cv::Mat img = render_map(room, local_map_frame(agent, style), MapOverlay{}, MapVariant::kFull, style);
    int n = 0;
    const cv::Point2f c = centroid(img, Rgb8{120, 35, 35}, &n);  // table, mixed with obstacle grey
    ASSERT_GT(n, 20) << "yaw " << yaw;
    EXPECT_NEAR(c.x, 64.0f, 1.5f) << "yaw " << yaw;  // straight ahead ...
    EXPECT_NEAR(c.y, 64.0f - 3.0f / 0.125f, 1.5f) << "yaw " << yaw;  // ... 24 px above the centre
  }
  // Facing +x from (4, 5.5): the table is 4.5 m ahead (above the centre), the y = 0 wall is
  // 5.4 m to the agent's right (right of the centre), the floor 5 m to its left.
  const Pose2 agent{4.0f, 5.5f, 0.0f};
  const cv::Mat img = render_map(room, local_map_frame(agent, style), MapOverlay{}, MapVariant::kFull, style);
  const cv::Point2f table = centroid(img, Rgb8{120, 35, 35});
  EXPECT_NEAR(table.x, 64.0f, 1.5f);
  EXPECT_NEAR(table.y, 64.0f - 4.5f / 0.125f, 1.5f);
  const int wall_col = 64 + static_cast<int>((5.5f - 0.1f) / 0.125f);  // wall centre at y = 0.1
  EXPECT_FALSE(is(img, 64, wall_col, style.unknown));
  EXPECT_TRUE(is(img, 64, 64 - static_cast<int>(5.0f / 0.125f), kFloor));  // 5 m to the left: floor
}

TEST(FusionMap, VariantsAndLabels) {
  const TopDownMap room = synthetic_room();
  MapStyle style;
  style.size_px = 128;
  const MapOverlay o = history_overlay();
  const MapFrame frame = local_map_frame(*o.agent, style);
  const cv::Mat full = render_map(room, frame, o, MapVariant::kFull, style);
  const cv::Mat unnumbered = render_map(room, frame, o, MapVariant::kUnnumbered, style);
  const cv::Mat blank = render_map(room, frame, o, MapVariant::kBlank, style);
  // The labels read back from the 128-pixel image are exactly the given ids.
  EXPECT_EQ(read_labels(full, style), (std::multiset<int>{3, 7, 12}));
  EXPECT_TRUE(read_labels(unnumbered, style).empty());
  int label_px = 0;
  centroid(unnumbered, style.label_bg, &label_px);
  EXPECT_EQ(label_px, 0);
  // Everything but the labels is shared: the images differ only inside the label boxes.
  cv::Mat diff;
  cv::absdiff(full, unnumbered, diff);
  EXPECT_GT(cv::countNonZero(diff.reshape(1)), 0);
  EXPECT_LT(cv::countNonZero(diff.reshape(1)), 3 * 3 * 7 * 9);
  // Trajectory, locations and the agent marker are all drawn.
  for (const Rgb8& c : {style.trajectory, style.location, style.agent}) {
    int n = 0;
    centroid(unnumbered, c, &n);
    EXPECT_GT(n, 0);
  }
  // The agent marker sits at the centre of a local map.
  const cv::Point2f a = centroid(full, style.agent);
  EXPECT_NEAR(a.x, 64.0f, 2.0f);
  EXPECT_NEAR(a.y, 64.0f, 2.5f);
  // Blank: nothing but background.
  int unknown = 0;
  centroid(blank, style.unknown, &unknown);
  EXPECT_EQ(unknown, 128 * 128);
  // Labels stay legible on the embedded 64-pixel default too.
  style.size_px = 64;
  EXPECT_EQ(read_labels(render_map(room, local_map_frame(*o.agent, style), o, MapVariant::kFull, style), style),
            (std::multiset<int>{3, 7, 12}));
  EXPECT_EQ(parse_map_variant("unnumbered"), MapVariant::kUnnumbered);
  EXPECT_THROW(parse_map_variant("numbered"), std::invalid_argument);
}

TEST(FusionMap, GoldenLocalMaps) {
  const TopDownMap room = synthetic_room();
  MapStyle style;
  style.size_px = 128;
  const MapOverlay o = history_overlay();
  const cv::Mat full = render_map(room, local_map_frame(*o.agent, style), o, MapVariant::kFull, style);
  // Same inputs, same pixels.
  const cv::Mat again = render_map(room, local_map_frame(*o.agent, style), o, MapVariant::kFull, style);
  EXPECT_EQ(cv::norm(full, again, cv::NORM_INF), 0.0);
  check_golden(full, "local_full_128.png");
  style.size_px = 512;
  check_golden(render_map(room, local_map_frame(*o.agent, style), o, MapVariant::kUnnumbered, style),
               "local_unnumbered_512.png");
}

TEST(FusionMap, SceneAndTargetMapsFromTheTsdf) {
  // The analytic room fused into a TSDF, drawn north-up with numbered camera locations; the
  // target map adds the table's footprint.
  const auto world = testing::make_room_world();
  const Intrinsics K = testing::small_intrinsics();
  TsdfConfig cfg;
  cfg.voxel_size = 0.08f;
  cfg.num_threads = 2;
  Tsdf tsdf(cfg);
  MapOverlay o;
  for (const auto& T : testing::room_trajectory(12)) {
    const auto f = testing::render(world, K, T);
    tsdf.integrate(f.depth, f.rgb, K, T);
    o.locations.emplace_back(T.translation().x(), T.translation().y());
  }
  MapStyle style;
  style.size_px = 128;
  const cv::Mat scene = render_scene_map(tsdf, {0.0f, 0.0f}, {6.0f, 5.0f}, 0.0f, o, MapVariant::kFull, style);
  MapOverlay with_target = o;
  with_target.target = TargetBox{{1.6f, 1.4f, 0.375f}, {1.2f, 0.8f, 0.75f}, 0.0f};
  const cv::Mat target = render_scene_map(tsdf, {0.0f, 0.0f}, {6.0f, 5.0f}, 0.0f, with_target, MapVariant::kFull, style);
  int n_scene = 0, n_target = 0;
  centroid(scene, style.target, &n_scene);
  const cv::Point2f tc = centroid(target, style.target, &n_target);
  EXPECT_EQ(n_scene, 0);
  EXPECT_GT(n_target, 40);
  // North-up: the table (x 1..2.2, y 1..1.8) is left of the centre and below it.
  const MapFrame frame = scene_map_frame({0.0f, 0.0f}, {6.0f, 5.0f}, style);
  const Eigen::Vector2f expect = frame.to_pixel({1.6f, 1.4f});
  EXPECT_NEAR(tc.x, expect.x(), 1.5f);
  EXPECT_NEAR(tc.y, expect.y(), 1.5f);
  EXPECT_LT(tc.x, 64.0f);
  EXPECT_GT(tc.y, 64.0f);
  std::multiset<int> expected;
  for (int i = 1; i <= 12; ++i) expected.insert(i);
  EXPECT_EQ(read_labels(scene, style), expected);
  check_golden(target, "scene_target_128.png");
}

// Pixels of exactly this colour inside `r` (clipped to the image).
int count_in(const cv::Mat& img, const cv::Rect& r, const Rgb8& v) {
  const cv::Rect clip = r & cv::Rect(0, 0, img.cols, img.rows);
  int n = 0;
  for (int y = clip.y; y < clip.y + clip.height; ++y) {
    for (int x = clip.x; x < clip.x + clip.width; ++x) n += is(img, y, x, v) ? 1 : 0;
  }
  return n;
}

// Bounding box of the pixels of exactly this colour (empty when none).
cv::Rect colour_box(const cv::Mat& img, const Rgb8& v) {
  cv::Mat mask(img.rows, img.cols, CV_8UC1, cv::Scalar(0));
  for (int r = 0; r < img.rows; ++r) {
    for (int c = 0; c < img.cols; ++c) {
      if (is(img, r, c, v)) mask.at<std::uint8_t>(r, c) = 255;
    }
  }
  return cv::boundingRect(mask);
}

TEST(FusionMap, LabelsNeverCoverTheAgentMarker) {
  // History locations crowd the agent: one under it, others 0.3-1 m away (1-4 px at 64 px), as
  // the latest history views of a navigation episode are. At every size the labels are all
  // readable, no label pixel lies in the arrow's rectangle, and the arrow is whole: its pixels
  // are those of the same map drawn without any location.
  const TopDownMap room = synthetic_room();
  MapOverlay o;
  o.agent = Pose2{6.0f, 6.0f, 0.7f};
  o.trajectory = {{3.0f, 6.0f}, {5.0f, 6.0f}, {6.0f, 6.0f}};
  o.locations = {{6.0f, 6.0f}, {6.3f, 6.2f}, {5.4f, 5.6f}, {5.0f, 6.0f}, {6.0f, 7.0f}};
  o.labels = {9, 8, 7, 10, 11};
  MapOverlay agent_only = o;
  agent_only.locations.clear();
  agent_only.labels.clear();
  for (const int px : {64, 96, 112, 128, 512}) {
    MapStyle style;
    style.size_px = px;
    const MapFrame frame = local_map_frame(*o.agent, style);
    const cv::Mat full = render_map(room, frame, o, MapVariant::kFull, style);
    const cv::Rect arrow = agent_marker_rect(frame, *o.agent, style);
    EXPECT_EQ(count_in(full, arrow, style.label_bg) + count_in(full, arrow, style.label_fg), 0) << px << " px";
    const cv::Mat alone = render_map(room, frame, agent_only, MapVariant::kFull, style);
    int arrow_px = 0;
    for (int r = 0; r < full.rows; ++r) {
      for (int c = 0; c < full.cols; ++c) {
        if (!is(alone, r, c, style.agent)) continue;
        ++arrow_px;
        EXPECT_TRUE(is(full, r, c, style.agent)) << px << " px: agent pixel (" << c << ", " << r << ") covered";
      }
    }
    EXPECT_GT(arrow_px, 15) << px << " px";
    if (style.digit_scale() == 1) {
      EXPECT_EQ(read_labels(full, style), (std::multiset<int>{7, 8, 9, 10, 11})) << px << " px";
    }
  }
}

TEST(FusionMap, MarksAreLegibleAtVitPatchScale) {
  // 112 px (the ViT map size, 14 px patches): the arrow is 7-9 px long and heading up (the local
  // map is heading-up), the trajectory 2 px wide, a location dot at least radius 2.
  const TopDownMap room = synthetic_room();
  MapStyle style;
  style.size_px = 112;
  MapOverlay o;
  o.agent = Pose2{6.0f, 6.0f, 0.0f};  // facing +x: the path behind the agent is image-down
  o.trajectory = {{2.0f, 6.0f}, {6.0f, 6.0f}};
  o.locations = {{3.0f, 6.0f}};
  const MapFrame frame = local_map_frame(*o.agent, style);
  const cv::Mat img = render_map(room, frame, o, MapVariant::kUnnumbered, style);
  const cv::Rect a = colour_box(img, style.agent);
  EXPECT_GE(a.height, 7);
  EXPECT_LE(a.height, 9);
  EXPECT_GE(a.width, 5);
  EXPECT_NEAR(a.x + 0.5 * a.width, 56.0, 1.0);
  // Trajectory: a vertical line below the agent, thickness 2 (OpenCV draws it 2-3 px wide).
  const int row = 56 + static_cast<int>(1.5f / frame.metres_per_px);
  int line = 0;
  for (int c = 0; c < img.cols; ++c) line += is(img, row, c, style.trajectory) ? 1 : 0;
  EXPECT_GE(line, 2);
  EXPECT_LE(line, 3);
  // The dot 3 m behind: a filled disc of radius >= 2 (13 px or more).
  int dot = 0;
  centroid(img, style.location, &dot);
  EXPECT_GE(dot, 13);
  EXPECT_GE(style.dot_radius(), 2);
  // Sizes grow with the map: 512 px marks are at least as large as before this scaling (2 px
  // line, radius 4 dots, arrow 20 px).
  style.size_px = 512;
  EXPECT_GE(style.line_px(), 2);
  EXPECT_GE(style.dot_radius(), 4);
  EXPECT_GE(style.agent_px(), 20);
  style.size_px = 64;
  EXPECT_GE(style.agent_px(), 7);
  EXPECT_GE(style.dot_radius(), 2);
}

TEST(FusionMap, GoalVariantDrawsTheGoal) {
  const TopDownMap room = synthetic_room();
  MapStyle style;
  style.size_px = 112;
  MapOverlay o = history_overlay();
  const MapFrame frame = local_map_frame(*o.agent, style);
  // No goal colour anywhere without the goal variant, or without a goal.
  o.goal = Eigen::Vector2f(8.0f, 3.0f);
  const cv::Mat full = render_map(room, frame, o, MapVariant::kFull, style);
  int n = 0;
  centroid(full, style.goal, &n);
  EXPECT_EQ(n, 0);
  MapOverlay no_goal = o;
  no_goal.goal.reset();
  EXPECT_EQ(cv::norm(render_map(room, frame, no_goal, MapVariant::kGoal, style), full, cv::NORM_INF), 0.0);
  // Inside the map: a disc of the goal colour centred on the goal's pixel; labels as kFull.
  const cv::Mat goal = render_map(room, frame, o, MapVariant::kGoal, style);
  const Eigen::Vector2f gp = frame.to_pixel(*o.goal);
  const cv::Point2f gc = centroid(goal, style.goal, &n);
  EXPECT_GE(n, 25);  // radius 3
  EXPECT_NEAR(gc.x + 0.5f, gp.x(), 1.0f);
  EXPECT_NEAR(gc.y + 0.5f, gp.y(), 1.0f);
  EXPECT_TRUE(is(goal, static_cast<int>(gp.y()), static_cast<int>(gp.x()), style.goal));
  EXPECT_EQ(read_labels(goal, style), (std::multiset<int>{3, 7, 12}));
  // Outside (30 m away): clipped to the border, in the goal's direction from the agent.
  o.goal = Eigen::Vector2f(36.0f, 6.0f);
  const cv::Mat far = render_map(room, frame, o, MapVariant::kGoal, style);
  const cv::Rect box = colour_box(far, style.goal);
  ASSERT_GT(box.area(), 0);
  EXPECT_TRUE(box.x == 0 || box.y == 0 || box.br().x == 112 || box.br().y == 112)
      << "goal disc at " << box.x << "," << box.y << " " << box.width << "x" << box.height;
  const Eigen::Vector2f dir = frame.to_pixel(*o.goal) - Eigen::Vector2f(56.0f, 56.0f);
  const Eigen::Vector2f got(box.x + 0.5f * box.width - 56.0f, box.y + 0.5f * box.height - 56.0f);
  EXPECT_GT(dir.normalized().dot(got.normalized()), 0.99f);
  EXPECT_EQ(parse_map_variant("goal"), MapVariant::kGoal);
  EXPECT_EQ(to_string(MapVariant::kGoal), "goal");
}

TEST(FusionMap, RejectsBadStyleAndOverlay) {
  MapStyle style;
  style.size_px = 4;
  try {
    style.validate();
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("size_px"), std::string::npos);
  }
  style = MapStyle{};
  MapOverlay o;
  o.locations = {{0.0f, 0.0f}};
  o.labels = {1, 2};
  EXPECT_THROW(render_map(synthetic_room(), local_map_frame({}, style), o, MapVariant::kFull, style),
               std::invalid_argument);
  EXPECT_THROW(scene_map_frame({1.0f, 1.0f}, {1.0f, 2.0f}, style), std::invalid_argument);
}

}  // namespace
}  // namespace insightmap::spatial
