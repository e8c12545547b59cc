// The drift guard of the static tasks (the scene counterpart of NavMemory's in test_harness): for a
// generated scene, what insightmapd feeds the model for QA / situated QA / grounding -- the views,
// the map pixels and the prompt text -- equals the corpus' examples pixel for pixel, with corpus
// settings that are not the defaults (fewer views, another map variant), taken from the
// checkpoint's corpus.json as the server takes them. Both the named scene ("procedural:<seed>") and
// an upload of the same RGB-D views are checked, and the coverage stop of the shared builder.
#include "insightmap/server/config.hpp"
#include "insightmap/server/sessions.hpp"

#include "insightmap/data/corpus.hpp"
#include "insightmap/data/navigation.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/spatial/simulator.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <unistd.h>

#include <filesystem>
#include <fstream>

namespace id = insightmap::data;
namespace is = insightmap::spatial;
namespace it = insightmap::tasks;
using namespace insightmap::server;

namespace {

constexpr std::uint64_t kSceneSeed = 3;

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && (a.empty() || cv::norm(a, b, cv::NORM_INF) == 0.0);
}

// Corpus settings unlike the server's defaults: 10 views (8 for grounding), unnumbered maps, 48 px views.
id::CorpusConfig corpus_config() {
  id::CorpusConfig c;
  c.seed = 11;
  c.scene_first = c.scene_last = kSceneSeed;
  c.statics.qa_views = 10;
  c.statics.grounding_views = 8;
  c.statics.view_px = 48;
  c.statics.map_px = 72;
  c.statics.map_variant = it::MapVariant::unnumbered;
  c.nav.map_variant = it::MapVariant::unnumbered;
  return c;
}

// The server's config after it read the checkpoint's corpus.json (apply_checkpoint_corpus).
ServerConfig served_config(const id::CorpusConfig& corpus) {
  const auto dir = std::filesystem::temp_directory_path() / ("im-scene-drift-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  {
    std::ofstream out(dir / id::kCheckpointCorpusFile);
    out << corpus.to_json().dump();
  }
  ServerConfig c;
  c.checkpoint = dir.string();
  const auto changed = apply_checkpoint_corpus(c);
  std::filesystem::remove_all(dir);
  EXPECT_NE(std::find(changed.begin(), changed.end(), "scene.max_views=10"), changed.end());
  EXPECT_NE(std::find(changed.begin(), changed.end(), "scene.map_variant=unnumbered"), changed.end());
  return c;
}

it::TaskConfig task_config(it::MapVariant variant) {
  it::TaskConfig t;
  t.map_variant = variant;
  return t;
}

struct CorpusScene {
  std::vector<id::Example> qa, sqa, ground;
};

const CorpusScene& corpus_scene() {
  static const CorpusScene cs = [] {
    CorpusScene s;
    id::SceneQuota q;
    q.scene_seed = kSceneSeed;
    q.qa = 3;
    q.sqa = 2;
    q.ground = 3;
    id::generate_scene(q, corpus_config(), [&](id::Example&& ex) {
      if (ex.task == it::TaskKind::qa) s.qa.push_back(std::move(ex));
      else if (ex.task == it::TaskKind::situated_qa) s.sqa.push_back(std::move(ex));
      else if (ex.task == it::TaskKind::grounding) s.ground.push_back(std::move(ex));
    }, nullptr);
    return s;
  }();
  return cs;
}

void expect_same_scene_input(const it::SceneInput& served, const id::Example& ex) {
  ASSERT_EQ(served.views.size(), ex.views.size()) << ex.id;
  for (std::size_t k = 0; k < ex.views.size(); ++k) {
    EXPECT_EQ(served.views[k].label, ex.views[k].label) << ex.id << " view " << k;
    EXPECT_TRUE(same_pixels(served.views[k].rgb, ex.views[k].rgb)) << ex.id << " view " << k;
    EXPECT_EQ(served.views[k].position_world, ex.views[k].position_world) << ex.id << " view " << k;
    EXPECT_EQ(served.views[k].yaw, ex.views[k].yaw) << ex.id << " view " << k;
  }
  EXPECT_TRUE(same_pixels(served.map.rgb, ex.map.rgb)) << ex.id << ": the scene map differs";
  EXPECT_EQ(served.map.variant, ex.map.variant) << ex.id;
  EXPECT_EQ(served.map.drawn_labels, ex.map.drawn_labels) << ex.id;
}

// The whole context the server lays out equals the corpus example's without its targets: every
// segment's kind, role, label, text and pixels.
void expect_same_context(const ModelRequest& r, const id::Example& ex, const it::TaskConfig& task) {
  const it::Context served = scene_request_context(r, task);
  const it::Context trained = id::to_context(ex, task, /*with_targets=*/false);
  ASSERT_EQ(served.segments.size(), trained.segments.size()) << ex.id;
  for (std::size_t i = 0; i < served.segments.size(); ++i) {
    const it::Segment &a = served.segments[i], &b = trained.segments[i];
    EXPECT_EQ(a.kind, b.kind) << ex.id << " segment " << i;
    EXPECT_EQ(a.role, b.role) << ex.id << " segment " << i;
    EXPECT_EQ(a.label, b.label) << ex.id << " segment " << i;
    EXPECT_EQ(a.text, b.text) << ex.id << " segment " << i;
    EXPECT_TRUE(same_pixels(a.image, b.image)) << ex.id << " segment " << i;
  }
  EXPECT_EQ(served.prefix_end, trained.prefix_end) << ex.id;
  EXPECT_EQ(it::segments_hash(served, 0, served.segments.size()),
            it::segments_hash(trained, 0, trained.segments.size()))
      << ex.id;
}

void expect_scene_matches_corpus(const SceneData& scene, const it::TaskConfig& task) {
  const CorpusScene& cs = corpus_scene();
  ASSERT_FALSE(cs.qa.empty());
  ASSERT_FALSE(cs.ground.empty());
  ASSERT_EQ(scene.views.size(), cs.qa.front().views.size());
  for (const auto* set : {&cs.qa, &cs.sqa}) {
    for (const auto& ex : *set) {
      expect_same_scene_input(scene.qa, ex);
      ModelRequest r;
      r.task = ex.task == it::TaskKind::qa ? Task::qa : Task::sqa;
      r.text = ex.question;
      r.situation = ex.situation;
      r.scene = std::shared_ptr<const SceneData>(&scene, [](const SceneData*) {});
      expect_same_context(r, ex, task);
    }
  }
  for (const auto& ex : cs.ground) {
    expect_same_scene_input(scene.ground, ex);
    ModelRequest r;
    r.task = Task::ground;
    r.text = ex.description;
    r.scene = std::shared_ptr<const SceneData>(&scene, [](const SceneData*) {});
    expect_same_context(r, ex, task);
    // Grounding answers name a frame by its label; the server maps it to this view's pose.
    const int f = ex.box.frame;
    ASSERT_GE(f, 1);
    ASSERT_LE(static_cast<std::size_t>(f), scene.ground.views.size());
    EXPECT_TRUE(scene.views[static_cast<std::size_t>(f - 1)].T_world_cam.matrix() ==
                ex.view_poses[static_cast<std::size_t>(f - 1)].matrix())
        << ex.id;
  }
}

// The candidate views of the corpus scene, as a robot would upload them.
std::vector<SceneViewInput> uploaded_candidates(const ServerConfig& c, float* floor_z) {
  const id::CorpusConfig corpus = corpus_config();
  const is::Scene scene = is::generate_apartment(kSceneSeed);
  const is::Simulator sim(scene, id::nav_simulator_config(corpus.nav));
  *floor_z = sim.navgrid().floor_z();
  std::vector<SceneViewInput> views;
  for (const auto& f : id::render_candidate_frames(sim, c.scene.statics())) {
    SceneViewInput in;
    in.rgb = f.rgb;
    in.depth_m = f.depth;
    in.T_world_cam = f.T_world_cam;
    in.camera = {f.intrinsics.width, f.intrinsics.height, f.intrinsics.fx, f.intrinsics.fy, f.intrinsics.cx,
                 f.intrinsics.cy};
    views.push_back(std::move(in));
  }
  return views;
}

}  // namespace

TEST(SceneDrift, NamedSceneFeedsTheModelTheCorpusInputs) {
  const ServerConfig c = served_config(corpus_config());
  SceneStore store(c.scene);
  const auto scene = store.add_named("procedural:" + std::to_string(kSceneSeed));
  EXPECT_EQ(scene->views.size(), 10u);
  EXPECT_EQ(scene->ground.views.size(), 8u);
  expect_scene_matches_corpus(*scene, task_config(it::MapVariant::unnumbered));
}

TEST(SceneDrift, UploadedViewsFeedTheModelTheCorpusInputs) {
  ServerConfig c = served_config(corpus_config());
  float floor_z = 0.0f;
  std::vector<SceneViewInput> views = uploaded_candidates(c, &floor_z);
  c.scene.floor_z = floor_z;  // the robot's floor, as its server config states it
  SceneStore store(c.scene);
  const auto scene = store.add(views);
  EXPECT_EQ(scene->input_views, views.size());
  expect_scene_matches_corpus(*scene, task_config(it::MapVariant::unnumbered));
  // The checkpoint's variant decides the prompt: a checkpoint trained on full maps refuses these.
  ModelRequest r;
  r.task = Task::qa;
  r.text = "How many chairs are there?";
  r.scene = scene;
  try {
    scene_request_context(r, task_config(it::MapVariant::full));
    FAIL() << "an unnumbered scene map must not be served to a full-map checkpoint";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("unnumbered"), std::string::npos) << e.what();
  }
}

// The coverage stop: views that add no uncovered voxel are never chosen, so an upload of 3 views
// and their 3 exact copies selects 3, while max_views would allow 10.
TEST(SceneDrift, DuplicateViewsAddNoCoverageAndAreNotSelected) {
  ServerConfig c = served_config(corpus_config());
  float floor_z = 0.0f;
  std::vector<SceneViewInput> all = uploaded_candidates(c, &floor_z);
  ASSERT_GE(all.size(), 40u);
  std::vector<SceneViewInput> views = {all[0], all[13], all[37]};
  for (int i = 0; i < 3; ++i) views.push_back(views[static_cast<std::size_t>(i)]);
  SceneStore store(c.scene);
  const auto scene = store.add(views);
  EXPECT_EQ(scene->views.size(), 3u);
  EXPECT_EQ(scene->input_views, 6u);
  // A view whose depth has no return in range is named.
  std::vector<SceneViewInput> empty = {all[0]};
  empty[0].depth_m = cv::Mat::zeros(all[0].depth_m.size(), CV_32FC1);
  try {
    store.add(empty);
    FAIL() << "a scene without depth cannot be built";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("upload_scene.views"), std::string::npos) << e.what();
  }
  std::vector<SceneViewInput> bad = {all[0]};
  bad[0].depth_m = cv::Mat::zeros(8, 8, CV_32FC1);
  try {
    store.add(bad);
    FAIL() << "a depth image of another size must be refused";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("scene frame 0"), std::string::npos) << e.what();
  }
}
