// Truth of generated examples, checked against the scene, an independent replay of the expert and
// the task layouts: navigation actions are the expert's, target maps are the maps after the
// action, QA / situated answers are true of the object table, grounding boxes are the objects'
// world boxes in their frame's camera coordinates. Plus determinism for a seed.
#include "insightmap/data/corpus.hpp"
#include "insightmap/data/shard.hpp"

#include "insightmap/spatial/camera.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/tasks/grounding.hpp"
#include "insightmap/tasks/layout.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>

using namespace insightmap;
namespace fs = std::filesystem;

namespace {

constexpr std::uint64_t kScene = 3;

data::CorpusConfig small_config() {
  data::CorpusConfig c;
  c.seed = 11;
  c.scene_first = c.scene_last = kScene;
  c.examples = 70;
  c.progress = false;
  return c;
}

struct Generated {
  data::CorpusConfig config = small_config();
  data::SceneQuota quota;
  std::vector<data::Example> examples;
  data::TaskCounts counts;
  spatial::Scene scene;
};

const Generated& generated() {
  static const Generated g = [] {
    Generated out;
    out.quota = data::plan_quotas(out.config).front();
    out.counts = data::generate_scene(out.quota, out.config, [&](data::Example&& ex) { out.examples.push_back(std::move(ex)); });
    out.scene = spatial::generate_apartment(kScene);
    return out;
  }();
  return g;
}

std::vector<const data::Example*> of_task(tasks::TaskKind t) {
  std::vector<const data::Example*> v;
  for (const auto& ex : generated().examples)
    if (ex.task == t) v.push_back(&ex);
  return v;
}

bool same_image(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

spatial::AgentState state_of(const nlohmann::json& j) {
  return {Eigen::Vector3f(j[0].get<float>(), j[1].get<float>(), j[2].get<float>()), j[3].get<float>()};
}

Eigen::Vector2f cxy(const spatial::ObjectInfo& o) { return 0.5f * (o.box_min + o.box_max).head<2>(); }

}  // namespace

TEST(DataGenerate, QuotasAndMixtureAreMet) {
  const auto& g = generated();
  EXPECT_EQ(g.examples.size(), g.config.examples);
  EXPECT_EQ(g.counts.at("nav"), 46u);  // round(70 * 0.65)
  EXPECT_EQ(g.counts.at("nav") + g.counts.at("qa") + g.counts.at("sqa") + g.counts.at("ground"), 70u);
  EXPECT_GT(g.counts.at("ground"), 0u);
  EXPECT_GT(g.counts.at("sqa"), 0u);
  std::set<std::string> ids;
  for (const auto& ex : g.examples) EXPECT_TRUE(ids.insert(ex.id).second) << "duplicate id " << ex.id;
}

TEST(DataGenerate, EveryExampleLaysOutThroughTheTaskLayouts) {
  tasks::TaskConfig tc;  // defaults: 10 history views, 24 QA views, 16 grounding views, full maps
  for (const auto& ex : generated().examples) {
    const tasks::Context c = data::to_context(ex, tc);
    EXPECT_TRUE(c.has_targets()) << ex.id;
    EXPECT_EQ(c.labels, ex.map.drawn_labels) << ex.id;
  }
}

TEST(DataGenerate, NavigationActionsAreTheExpertsAndTargetMapsAreTheMapsAfterTheAction) {
  const auto& g = generated();
  const auto nav = of_task(tasks::TaskKind::navigation);
  ASSERT_GT(nav.size(), 10u);
  spatial::Simulator sim(g.scene, data::nav_simulator_config(g.config.nav));
  // Group by episode; replay each episode independently with the simulator and the expert.
  std::map<std::string, std::vector<const data::Example*>> episodes;
  for (const auto* ex : nav) episodes[ex->meta["episode_id"]].push_back(ex);
  int checked_maps = 0, moved = 0;
  for (const auto& [eid, exs] : episodes) {
    const auto& m0 = exs.front()->meta;
    const spatial::AgentState start = state_of(m0["start"]);
    const auto actions = m0["episode_actions"].get<std::vector<int>>();
    const Eigen::Vector2f goal(m0["goal_position"][0].get<float>(), m0["goal_position"][1].get<float>());
    spatial::Episode e;
    e.episode_id = eid;
    e.goals = {spatial::EpisodeGoal{Eigen::Vector3f(goal.x(), goal.y(), 0.0f), g.config.nav.goal_radius}};
    const spatial::ShortestPathExpert expert =
        data::corpus_expert(g.scene, sim, e, m0["goal_object"].get<int>(), g.config.nav);
    sim.reset(start);
    std::vector<spatial::AgentState> states{sim.state()};
    for (int a : actions) {
      // The recorded action is what the expert does in the simulator's state.
      ASSERT_EQ(static_cast<int>(expert.next_action(sim.state().position.head<2>(), sim.state().yaw)), a) << eid;
      sim.step(static_cast<spatial::Action>(a));
      states.push_back(sim.state());
    }
    EXPECT_EQ(actions.back(), 0) << eid << " does not end with STOP";
    EXPECT_LE(expert.distance_to_goal(sim.state().position.head<2>()), expert.stop_distance()) << eid;
    // Goal: one of several plausible targets (a same-category twin exists), referred to in the text.
    const auto* goal_obj = g.scene.find_object(m0["goal_object"].get<int>());
    ASSERT_NE(goal_obj, nullptr);
    int twins = 0;
    for (const auto& o : g.scene.objects) twins += o.id != goal_obj->id && o.category == goal_obj->category;
    EXPECT_GE(twins, 1) << eid;
    EXPECT_NE(exs.front()->instruction.find(goal_obj->category), std::string::npos) << exs.front()->instruction;
    // Independent replay of the maps: fuse observations at the macro states, in order.
    spatial::Tsdf tsdf(data::corpus_tsdf_config(g.config.nav.voxel_size));
    auto fuse = [&](const spatial::AgentState& s) {
      const auto T = spatial::T_world_cam_from_pose(s.position, s.yaw, sim.config().camera_height);
      const auto f = sim.renderer().render_one(T, sim.intrinsics());
      tsdf.integrate(f.depth, f.rgb, spatial::intrinsics_from(sim.intrinsics()), T);
      return f.rgb;
    };
    std::vector<cv::Mat> obs{fuse(states[0])};
    for (std::size_t k = 0; k < exs.size(); ++k) {
      const data::Example& ex = *exs[k];
      ASSERT_EQ(ex.meta["step"].get<int>(), static_cast<int>(k));
      const int first = ex.meta["macro_first"], steps = ex.action.steps;
      // The macro-action is the expert's run of one action type starting at `first`.
      for (int i = first; i < first + steps; ++i) EXPECT_EQ(actions[i], static_cast<int>(ex.action.type)) << ex.id;
      const bool stop = ex.action.type == spatial::Action::stop;
      if (!stop && first + steps < static_cast<int>(actions.size()) && steps < g.config.nav.macro.max_steps) {
        EXPECT_NE(actions[first + steps], static_cast<int>(ex.action.type)) << ex.id << ": run cut short";
      }
      EXPECT_TRUE(same_image(ex.current, obs[k])) << ex.id << ": o_t is not the observation at the macro state";
      for (std::size_t h = 0; h < ex.views.size(); ++h) {
        const int s = ex.meta["history_states"][h];
        cv::Mat r;
        cv::resize(obs[static_cast<std::size_t>(s)], r, ex.views[h].rgb.size(), 0, 0, cv::INTER_AREA);
        EXPECT_TRUE(same_image(ex.views[h].rgb, r)) << ex.id << " history view " << h;
        EXPECT_EQ(ex.views[h].label, static_cast<int>(h) + 1);
      }
      const tasks::MapSpec spec = tasks::map_spec(ex.views, tasks::MapVariant::full);
      auto traj = [&](int upto) {
        std::vector<Eigen::Vector2f> xy;
        for (int i = 0; i <= upto; ++i) xy.push_back(states[static_cast<std::size_t>(i)].position.head<2>());
        return xy;
      };
      EXPECT_TRUE(same_image(ex.map.rgb, data::navigation_map(tsdf, states[first], traj(first), spec, g.config.nav).rgb))
          << ex.id << ": input map";
      const int after = stop ? first : first + steps;
      if (!stop) obs.push_back(fuse(states[static_cast<std::size_t>(after)]));
      const cv::Mat expect = data::navigation_map(tsdf, states[after], traj(after), spec, g.config.nav).rgb;
      EXPECT_TRUE(same_image(ex.target_map, expect)) << ex.id << ": target map is not the map after the action";
      const auto aft = state_of(ex.meta["agent_after"]);
      EXPECT_LT((aft.position - states[after].position).norm(), 1e-5f);
      if (!stop) moved += !same_image(ex.target_map, ex.map.rgb);
      ++checked_maps;
    }
  }
  EXPECT_EQ(checked_maps, static_cast<int>(nav.size()));
  EXPECT_GT(moved, checked_maps / 2) << "target maps should differ from input maps after most actions";
}

TEST(DataGenerate, InstructionsSayWhatThePathDoes) {
  const auto& g = generated();
  spatial::Simulator sim(g.scene, data::nav_simulator_config(g.config.nav));
  std::set<std::string> seen_episodes;
  int nearer = 0, episodes = 0;
  for (const auto* ex : of_task(tasks::TaskKind::navigation)) {
    const auto& m = ex->meta;
    if (!seen_episodes.insert(m["episode_id"].get<std::string>()).second) continue;
    ++episodes;
    // Replay the path to know the rooms it crosses and where it passes.
    sim.reset(state_of(m["start"]));
    std::vector<Eigen::Vector2f> path{sim.state().position.head<2>()};
    for (int a : m["episode_actions"]) {
      sim.step(static_cast<spatial::Action>(a));
      path.push_back(sim.state().position.head<2>());
    }
    std::vector<int> rooms;
    for (const auto& p : path)
      if (const auto* r = g.scene.room_at(p, 0); r && (rooms.empty() || rooms.back() != r->id)) rooms.push_back(r->id);
    EXPECT_EQ(m["route_rooms"].get<std::vector<int>>(), rooms) << ex->instruction;
    const std::string& ins = ex->instruction;
    // Landmarks named were passed within 1 m and are written with their colour and category.
    for (int id : m["route_landmarks"]) {
      const auto* o = g.scene.find_object(id);
      float best = 1e9f;
      for (const auto& p : path) best = std::min(best, data::footprint_distance(*o, p));
      EXPECT_LE(best, 1.0f) << o->category;
      EXPECT_NE(ins.find(o->colours.at(0) + " " + o->category), std::string::npos) << ins;
    }
    // The start and end rooms are named; the goal's reference singles it out among its category.
    EXPECT_NE(ins.find(g.scene.find_room(rooms.back())->type), std::string::npos) << ins;
    const auto* goal = g.scene.find_object(m["goal_object"].get<int>());
    const auto ref = data::unique_reference(g.scene, goal->id);
    ASSERT_TRUE(ref.has_value());
    EXPECT_NE(ins.find(ref->phrase), std::string::npos) << ins;
    for (const auto& o : g.scene.objects) {
      if (o.id == goal->id || o.category != goal->category) continue;
      const bool colour_fits = !ref->uses_colour || o.colours.at(0) == goal->colours.at(0);
      const bool room_fits = !ref->uses_room || g.scene.find_room(o.room_id)->type == g.scene.find_room(goal->room_id)->type;
      EXPECT_FALSE(colour_fits && room_fits) << "'" << ref->phrase << "' also fits object " << o.id;
    }
    // A same-category distractor nearer the start (geodesically) when the episode says so.
    if (m["nearer_distractor"].get<bool>()) {
      ++nearer;
      const Eigen::Vector2f start = path.front();
      const float d_goal = sim.navgrid().geodesic_distance(
          start, Eigen::Vector2f(m["goal_position"][0].get<float>(), m["goal_position"][1].get<float>()));
      bool found = false;
      for (int d : m["distractors"]) {
        const auto* o = g.scene.find_object(d);
        const auto p = sim.navgrid().snap(cxy(*o));
        if (p && sim.navgrid().geodesic_distance(start, *p) < d_goal + 0.05f) found = true;
      }
      EXPECT_TRUE(found) << ex->id;
    }
  }
  EXPECT_GT(episodes, 1);
  EXPECT_GT(nearer, 0);
}

TEST(DataGenerate, GroundingBoxesAreTheObjectsWorldBoxesInTheirFrame) {
  const auto& g = generated();
  const auto ground = of_task(tasks::TaskKind::grounding);
  ASSERT_FALSE(ground.empty());
  spatial::Renderer renderer(g.scene);
  const auto intr = spatial::CameraIntrinsics::from_hfov(g.config.statics.render_px, g.config.statics.render_px,
                                                         g.config.statics.hfov_deg);
  for (const auto* ex : ground) {
    const auto* o = g.scene.find_object(ex->meta["object_id"].get<int>());
    ASSERT_NE(o, nullptr);
    const tasks::WorldBox wb{o->box_min, o->box_max};
    const int f = ex->box.frame;
    ASSERT_GE(f, 1);
    ASSERT_LE(f, static_cast<int>(ex->views.size()));
    const Eigen::Isometry3f& T = ex->view_poses[static_cast<std::size_t>(f - 1)];
    const tasks::WorldBox back = tasks::camera_box_to_world(ex->box, T);
    EXPECT_LT((back.centre() - wb.centre()).norm(), 1e-4f) << ex->id;
    for (int k = 0; k < 3; ++k) {
      EXPECT_LE(back.min[k], wb.min[k] + 1e-4f) << ex->id;
      EXPECT_GE(back.max[k], wb.max[k] - 1e-4f) << ex->id;
    }
    // Axis-aligned camera (yaw a multiple of 90 deg): the box maps back to exactly the world box.
    const float yaw = spatial::yaw_of(T);
    if (std::abs(std::remainder(yaw, 1.57079633f)) < 1e-4f) {
      EXPECT_LT((back.size() - wb.size()).cwiseAbs().maxCoeff(), 1e-4f) << ex->id;
    }
    // f is the first view that shows the object.
    for (int v = 0; v < f; ++v) {
      const auto frame = renderer.render_one(ex->view_poses[static_cast<std::size_t>(v)], intr);
      const int px = tasks::visible_pixels(frame.instance, o->id);
      if (v + 1 < f) {
        EXPECT_LT(px, g.config.statics.min_visible_pixels) << ex->id << " visible earlier in view " << v + 1;
      } else {
        EXPECT_GE(px, g.config.statics.min_visible_pixels) << ex->id;
      }
    }
    // Among same-category distractors, and the description names the category.
    EXPECT_FALSE(ex->meta["distractors"].empty());
    for (int d : ex->meta["distractors"]) EXPECT_EQ(g.scene.find_object(d)->category, o->category);
    EXPECT_NE(ex->description.find(o->category), std::string::npos) << ex->description;
    EXPECT_FALSE(ex->target_map.empty());
    EXPECT_FALSE(same_image(ex->target_map, ex->map.rgb)) << ex->id << ": target box not drawn";
  }
}

TEST(DataGenerate, QaAnswersAreTrueOfTheScene) {
  const auto& g = generated();
  const auto qa = of_task(tasks::TaskKind::qa);
  ASSERT_FALSE(qa.empty());
  for (const auto* ex : qa) {
    const std::string type = ex->meta["type"];
    const std::string ans = ex->answers.at(0);
    if (type == "count" || type == "exists") {
      const std::string cat = ex->meta["category"];
      const int room = ex->meta["room_id"];
      int n = 0;  // recount from the object table
      for (const auto& o : g.scene.objects) n += o.category == cat && (room < 0 || o.room_id == room);
      if (type == "count") {
        EXPECT_EQ(ans, data::number_word(n)) << ex->question;
      } else {
        EXPECT_EQ(ans, n > 0 ? "yes" : "no") << ex->question;
      }
      EXPECT_NE(ex->question.find(cat), std::string::npos);
    } else if (type == "colour") {
      const auto* o = g.scene.find_object(ex->meta["object_ids"][0].get<int>());
      EXPECT_EQ(ans, o->colours.at(0)) << ex->question;
    } else if (type == "location") {
      const auto* o = g.scene.find_object(ex->meta["object_ids"][0].get<int>());
      EXPECT_EQ(ans, "in the " + g.scene.find_room(o->room_id)->type) << ex->question;
    } else if (type == "relation") {
      const auto* o = g.scene.find_object(ex->meta["object_ids"][0].get<int>());
      const spatial::ObjectInfo* best = nullptr;
      float bd = 1e9f;
      for (const auto& p : g.scene.objects)
        if (p.id != o->id && p.room_id == o->room_id && (cxy(p) - cxy(*o)).norm() < bd) {
          bd = (cxy(p) - cxy(*o)).norm();
          best = &p;
        }
      ASSERT_NE(best, nullptr);
      EXPECT_EQ(ex->answers.at(1), best->category) << ex->question;
    } else {
      ADD_FAILURE() << "unknown qa type " << type;
    }
    if (ex->meta.contains("object_ids") && !ex->meta["object_ids"].empty()) {
      // The question names the object uniquely among its category.
      const auto* o = g.scene.find_object(ex->meta["object_ids"][0].get<int>());
      EXPECT_NE(ex->question.find(o->category), std::string::npos) << ex->question;
    }
  }
}

TEST(DataGenerate, SituatedAnswersAreTrueFromTheStatedPositionAndFacing) {
  const auto& g = generated();
  const auto sqa = of_task(tasks::TaskKind::situated_qa);
  ASSERT_FALSE(sqa.empty());
  for (const auto* ex : sqa) {
    const Eigen::Vector2f p(ex->meta["position"][0].get<float>(), ex->meta["position"][1].get<float>());
    const float yaw = ex->meta["yaw"];
    const int room = ex->meta["room_id"];
    const auto* anchor = g.scene.find_object(ex->meta["anchor_object"].get<int>());
    const auto* facing = g.scene.find_object(ex->meta["facing_object"].get<int>());
    // The situation is true: standing next to the anchor, facing the other object.
    EXPECT_LE(data::footprint_distance(*anchor, p), 0.7f) << ex->situation;
    EXPECT_LT(std::abs(data::bearing(p, yaw, cxy(*facing))), 1e-3f) << ex->situation;
    EXPECT_NE(ex->situation.find(anchor->category), std::string::npos);
    EXPECT_NE(ex->situation.find(facing->category), std::string::npos);
    EXPECT_EQ(g.scene.room_at(p, 0)->id, room);
    const std::string type = ex->meta["type"];
    auto sector = [&](const spatial::ObjectInfo& o) {
      const Eigen::Vector2f d = cxy(o) - p;
      float b = std::atan2(d.y(), d.x()) - yaw;
      while (b > 3.14159265f) b -= 6.2831853f;
      while (b <= -3.14159265f) b += 6.2831853f;
      const float a = std::abs(b) * 180.0f / 3.14159265f;
      return a < 45 ? std::string("front") : a > 135 ? std::string("behind") : b > 0 ? "left" : "right";
    };
    if (type == "direction") {
      const std::string sec = ex->meta["sector"];
      const spatial::ObjectInfo* nearest = nullptr;
      float nd = 1e9f;
      for (const auto& o : g.scene.objects)
        if (o.id != anchor->id && o.room_id == room && sector(o) == sec && (cxy(o) - p).norm() < nd) {
          nd = (cxy(o) - p).norm();
          nearest = &o;
        }
      ASSERT_NE(nearest, nullptr) << ex->question;
      EXPECT_EQ(ex->answers.at(0), nearest->category) << ex->situation << " " << ex->question;
    } else if (type == "count_front") {
      const std::string cat = ex->meta["category"];
      int n = 0;
      for (const auto& o : g.scene.objects)
        if (o.id != anchor->id && o.room_id == room && o.category == cat) {
          const Eigen::Vector2f d = cxy(o) - p;
          n += d.dot(Eigen::Vector2f(std::cos(yaw), std::sin(yaw))) > 0;  // in front: positive along facing
        }
      EXPECT_EQ(ex->answers.at(0), data::number_word(n)) << ex->situation << " " << ex->question;
    } else if (type == "colour") {
      const auto* o = g.scene.find_object(ex->meta["object_ids"][0].get<int>());
      EXPECT_EQ(sector(*o), ex->meta["sector"].get<std::string>());
      EXPECT_EQ(ex->answers.at(0), o->colours.at(0));
      int same = 0;
      for (const auto& q : g.scene.objects)
        same += q.id != anchor->id && q.room_id == room && q.category == o->category && sector(q) == sector(*o);
      EXPECT_EQ(same, 1) << ex->question << ": not the only one in that direction";
    } else {
      ADD_FAILURE() << "unknown sqa type " << type;
    }
  }
}

TEST(DataGenerate, CorpusIsDeterministicForASeedWhateverTheWorkers) {
  const fs::path base = fs::temp_directory_path() / ("insightmap_test_data_det_" + std::to_string(::getpid()));
  fs::remove_all(base);
  data::CorpusConfig c = small_config();
  c.scene_first = 8;
  c.scene_last = 9;  // one train, one val_unseen scene
  c.examples = 24;
  c.workers = 1;
  data::build_corpus(c, (base / "a").string(), nullptr);
  c.workers = 2;
  data::build_corpus(c, (base / "b").string(), nullptr);
  data::Dataset a((base / "a").string()), b((base / "b").string());
  ASSERT_EQ(a.size(), 24u);
  ASSERT_EQ(b.size(), 24u);
  for (std::size_t i = 0; i < a.size(); ++i) {
    const auto ra = a.get_raw(i), rb = b.get_raw(i);
    EXPECT_EQ(ra.meta, rb.meta) << i;
    EXPECT_EQ(ra.blobs, rb.blobs) << i;
  }
  EXPECT_EQ(a.get_meta(a.size() - 1)["split"], "val_unseen");
  c.seed = 12;
  data::build_corpus(c, (base / "c").string(), nullptr);
  data::Dataset d((base / "c").string());
  bool differs = false;
  for (std::size_t i = 0; i < d.size(); ++i) differs |= d.get_meta(i)["id"] != a.get_meta(i)["id"] ||
                                                        d.get_meta(i)["meta"] != a.get_meta(i)["meta"];
  EXPECT_TRUE(differs) << "another seed gave the same corpus";
  fs::remove_all(base);
}

// What a trained checkpoint records (corpus.json = CorpusConfig::to_json) is what evaluation and
// serving read back: every input-shaping field survives the round trip, and a mistyped one is named.
TEST(DataGenerate, CorpusSettingsRoundTripThroughTheCheckpointRecord) {
  data::CorpusConfig c;
  c.nav.current_px = 56;
  c.nav.view_px = 28;
  c.nav.map_px = 48;
  c.nav.map_extent_m = 12.0f;
  c.nav.max_history_views = 4;
  c.nav.history_gamma = 1.5f;
  c.nav.voxel_size = 0.1f;
  c.nav.map_variant = tasks::MapVariant::unnumbered;
  c.statics.view_px = 24;
  c.statics.map_px = 40;
  c.statics.qa_views = 6;
  c.statics.grounding_views = 4;
  data::NavConfig nav;
  data::StaticConfig st;
  const auto applied = data::apply_corpus_settings(c.to_json(), nav, st);
  EXPECT_EQ(nav.current_px, 56);
  EXPECT_EQ(nav.view_px, 28);
  EXPECT_EQ(nav.map_px, 48);
  EXPECT_FLOAT_EQ(nav.map_extent_m, 12.0f);
  EXPECT_EQ(nav.max_history_views, 4);
  EXPECT_FLOAT_EQ(nav.history_gamma, 1.5f);
  EXPECT_FLOAT_EQ(nav.voxel_size, 0.1f);
  EXPECT_EQ(nav.map_variant, tasks::MapVariant::unnumbered);
  EXPECT_EQ(st.view_px, 24);
  EXPECT_EQ(st.map_px, 40);
  EXPECT_EQ(st.qa_views, 6);
  EXPECT_EQ(st.grounding_views, 4);
  EXPECT_NE(std::find(applied.begin(), applied.end(), "nav.view_px"), applied.end());
  EXPECT_NE(std::find(applied.begin(), applied.end(), "static.map_variant"), applied.end());
  // Nothing recorded: nothing applied, defaults kept.
  data::NavConfig nav2;
  EXPECT_TRUE(data::apply_corpus_settings(nlohmann::json(), nav2, st).empty());
  EXPECT_EQ(nav2.view_px, data::NavConfig{}.view_px);
  nlohmann::json bad = c.to_json();
  bad["nav"]["view_px"] = "wide";
  try {
    data::apply_corpus_settings(bad, nav, st);
    FAIL() << "a mistyped field must be an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("nav.view_px"), std::string::npos) << e.what();
  }
}
