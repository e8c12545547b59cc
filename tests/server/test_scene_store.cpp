// The scene store's bound (issue 18): at max_scenes an upload evicts the least recently used scene
// that no request holds and that has been idle for scene.evict_idle_ms; with none such it is
// refused before any fusion work. Real uploads through the corpus' scene builder.
#include "insightmap/server/sessions.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <thread>

using namespace insightmap::server;

namespace {

// Three views of a wall 2 m in front of the camera, turned by 30 degrees each.
std::vector<SceneViewInput> wall_views(int shade) {
  std::vector<SceneViewInput> v(3);
  for (int i = 0; i < 3; ++i) {
    v[i].camera = {32, 24, 30.0f, 30.0f, 16.0f, 12.0f};
    v[i].rgb = cv::Mat(24, 32, CV_8UC3, cv::Scalar(shade, 100, 50 + 40 * i));
    v[i].depth_m = cv::Mat(24, 32, CV_32FC1, cv::Scalar(2.0f));
    // Camera looks along +x (optical z), y down = -world z, at 1.2 m.
    Eigen::Matrix3f R;
    R << 0, 0, 1, -1, 0, 0, 0, -1, 0;
    v[i].T_world_cam.linear() = Eigen::AngleAxisf(0.5f * i, Eigen::Vector3f::UnitZ()).toRotationMatrix() * R;
    v[i].T_world_cam.translation() = Eigen::Vector3f(0, 0, 1.2f);
  }
  return v;
}

SceneConfig small_store(int evict_idle_ms) {
  SceneConfig c;
  c.max_scenes = 2;
  c.evict_idle_ms = evict_idle_ms;
  c.max_views = 3;
  c.grounding_views = 3;
  c.view_px = 16;
  c.map_px = 32;
  return c;
}

}  // namespace

TEST(SceneStore, FullStoreEvictsTheLeastRecentlyUsedIdleScene) {
  SceneStore store(small_store(0));
  const std::string a = store.add(wall_views(10))->id;
  const std::string b = store.add(wall_views(20))->id;
  ASSERT_EQ(store.size(), 2u);
  ASSERT_NE(store.find(a), nullptr);  // a is now more recently used than b
  const std::string c = store.add(wall_views(30))->id;
  EXPECT_EQ(store.size(), 2u);
  EXPECT_EQ(store.find(b), nullptr) << "the least recently used scene goes";
  EXPECT_NE(store.find(a), nullptr);
  EXPECT_NE(store.find(c), nullptr);
  EXPECT_EQ(store.evicted(), 1u);
}

TEST(SceneStore, ScenesInUseOrRecentlyUsedAreNeverEvicted) {
  SceneStore store(small_store(0));
  const auto held_a = store.add(wall_views(10));
  const auto held_b = store.add(wall_views(20));
  try {
    store.add(wall_views(30));
    FAIL() << "a full store of scenes in use took another";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("too many scenes (2/2)"), std::string::npos) << e.what();
  }
  EXPECT_NE(store.find(held_a->id), nullptr);
  EXPECT_NE(store.find(held_b->id), nullptr);

  SceneStore patient(small_store(60000));
  patient.add(wall_views(10));
  patient.add(wall_views(20));
  EXPECT_THROW(patient.add(wall_views(30)), std::runtime_error) << "nothing has been idle for 60 s";
  EXPECT_EQ(patient.evicted(), 0u);
}
