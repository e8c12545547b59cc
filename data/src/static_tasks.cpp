// Static tasks: view selection + scene map, ScanQA-like QA, SQA3D-like situated QA, ScanRefer-like
// grounding. Every answer is computed from the scene's object table (Scene::objects / rooms).
#include "insightmap/data/static_tasks.hpp"

#include "insightmap/data/navigation.hpp"
#include "insightmap/spatial/view_selection.hpp"
#include "insightmap/tasks/map_bridge.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <unordered_map>
#include <set>
#include <stdexcept>

namespace insightmap::data {

namespace {

constexpr float kPi = 3.14159265358979f;
constexpr float kDeg = kPi / 180.0f;
using json = nlohmann::json;

Eigen::Vector2f centre_xy(const spatial::ObjectInfo& o) { return 0.5f * (o.box_min + o.box_max).head<2>(); }
std::string colour_of(const spatial::ObjectInfo& o) { return o.colours.empty() ? std::string() : o.colours.front(); }
std::string with_colour(const spatial::ObjectInfo& o) {
  const std::string c = colour_of(o);
  return c.empty() ? o.category : c + " " + o.category;
}

// Rooms of a type: the phrase "the kitchen" names a room only if it is the only one of its type.
bool room_type_unique(const spatial::Scene& s, int room_id) {
  const std::string t = room_type(s, room_id);
  int n = 0;
  for (const auto& r : s.rooms) n += r.type == t;
  return !t.empty() && n == 1;
}

Example base_example(tasks::TaskKind task, const spatial::Scene& scene, const SceneViews& sv, int num_views,
                     const tasks::MapImage& map, const std::string& split, const std::string& id) {
  Example ex;
  ex.task = task;
  ex.id = id;
  ex.scene_id = scene.id;
  ex.split = split;
  ex.views.assign(sv.views.begin(), sv.views.begin() + num_views);
  ex.view_poses.assign(sv.poses.begin(), sv.poses.begin() + num_views);
  ex.map = map;
  return ex;
}

struct Question {
  std::string type;
  std::vector<std::string> phrasings;  // template rewrites of the same question
  std::vector<std::string> answers;    // answers[0] = the target text
  json meta;
};

}  // namespace

void StaticConfig::validate() const {
  auto bad = [](const std::string& f, double v, const std::string& why) {
    throw std::invalid_argument("StaticConfig::" + f + " = " + std::to_string(v) + ": " + why);
  };
  if (view_px < 16 || view_px > 1024) bad("view_px", view_px, "must be in 16..1024");
  if (render_px < view_px || render_px > 1024) bad("render_px", render_px, "must be in view_px..1024");
  if (map_px < 16 || map_px > 2048) bad("map_px", map_px, "must be in 16..2048");
  if (!(hfov_deg > 10.0f && hfov_deg < 170.0f)) bad("hfov_deg", hfov_deg, "must be in (10, 170)");
  if (qa_views < 1 || qa_views > 64) bad("qa_views", qa_views, "must be in 1..64");
  if (grounding_views < 1 || grounding_views > qa_views) bad("grounding_views", grounding_views, "must be in 1..qa_views");
  if (!(candidate_spacing >= 0.25f)) bad("candidate_spacing", candidate_spacing, "must be >= 0.25 m");
  if (candidate_yaws < 1 || candidate_yaws > 36) bad("candidate_yaws", candidate_yaws, "must be in 1..36");
  if (!(coverage_voxel >= 0.02f && coverage_voxel <= 1.0f)) bad("coverage_voxel", coverage_voxel, "must be in [0.02, 1] m");
  if (coverage_stride < 1 || coverage_stride > 64) bad("coverage_stride", coverage_stride, "must be in 1..64");
  if (!(coverage_range > 0.0f)) bad("coverage_range", coverage_range, "must be > 0 m");
  if (!(voxel_size >= 0.02f && voxel_size <= 0.5f)) bad("voxel_size", voxel_size, "must be in [0.02, 0.5] m");
  if (min_visible_pixels < 1) bad("min_visible_pixels", min_visible_pixels, "must be >= 1");
}

spatial::CoverageTable depth_coverage(const std::vector<SceneFrame>& frames, const StaticConfig& config) {
  config.validate();
  // Voxel keys packed into 64 bits, 21 bits per axis (+-2^20 voxels: +-100 km at 10 cm).
  constexpr std::int64_t kOffset = std::int64_t{1} << 20;
  auto key_of = [&](const Eigen::Vector3f& p) {
    const Eigen::Vector3f q = p / config.coverage_voxel;
    std::uint64_t k = 0;
    for (int a = 0; a < 3; ++a) {
      const std::int64_t i = static_cast<std::int64_t>(std::floor(q[a])) + kOffset;
      k = (k << 21) | static_cast<std::uint64_t>(std::clamp<std::int64_t>(i, 0, (kOffset << 1) - 1));
    }
    return k;
  };
  spatial::CoverageTable table;
  table.seen.resize(frames.size());
  std::unordered_map<std::uint64_t, std::uint32_t> index;
  for (std::size_t v = 0; v < frames.size(); ++v) {
    const SceneFrame& f = frames[v];
    const std::string name = "scene frame " + std::to_string(v);
    if (f.rgb.empty() || f.rgb.type() != CV_8UC3)
      throw std::invalid_argument(name + ": rgb must be a non-empty CV_8UC3 image");
    if (f.depth.type() != CV_32FC1 || f.depth.size() != f.rgb.size())
      throw std::invalid_argument(name + ": depth must be CV_32FC1 of the rgb's size " + std::to_string(f.rgb.cols) +
                                  "x" + std::to_string(f.rgb.rows) + ", got " + std::to_string(f.depth.cols) + "x" +
                                  std::to_string(f.depth.rows));
    if (f.intrinsics.width != f.rgb.cols || f.intrinsics.height != f.rgb.rows)
      throw std::invalid_argument(name + ": intrinsics are " + std::to_string(f.intrinsics.width) + "x" +
                                  std::to_string(f.intrinsics.height) + " but the images are " +
                                  std::to_string(f.rgb.cols) + "x" + std::to_string(f.rgb.rows));
    f.intrinsics.validate();
    std::vector<std::uint32_t> seen;
    for (int y = 0; y < f.depth.rows; y += config.coverage_stride) {
      const float* row = f.depth.ptr<float>(y);
      for (int x = 0; x < f.depth.cols; x += config.coverage_stride) {
        const float d = row[x];
        if (!(d > 0.0f && d <= config.coverage_range)) continue;  // no return, or too far to count
        const Eigen::Vector3f p_cam((static_cast<float>(x) - f.intrinsics.cx) / f.intrinsics.fx * d,
                                    (static_cast<float>(y) - f.intrinsics.cy) / f.intrinsics.fy * d, d);
        const Eigen::Vector3f p_world = f.T_world_cam * p_cam;
        const auto [it, fresh] = index.emplace(key_of(p_world), static_cast<std::uint32_t>(table.points.size()));
        if (fresh)
          table.points.push_back((p_world / config.coverage_voxel).array().floor().matrix() * config.coverage_voxel +
                                 Eigen::Vector3f::Constant(0.5f * config.coverage_voxel));
        seen.push_back(it->second);
      }
    }
    std::sort(seen.begin(), seen.end());
    seen.erase(std::unique(seen.begin(), seen.end()), seen.end());
    table.seen[v] = std::move(seen);
  }
  return table;
}

SceneViews build_scene_views(const std::vector<SceneFrame>& frames, const StaticConfig& config, float floor_z) {
  if (frames.empty()) throw std::invalid_argument("scene builder: no views");
  const spatial::CoverageTable table = depth_coverage(frames, config);
  std::vector<spatial::CandidateView> cands(frames.size());
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const Eigen::Isometry3f& T = frames[i].T_world_cam;
    const Eigen::Vector3f fwd = T.rotation() * Eigen::Vector3f::UnitZ();
    cands[i].T_world_cam = T;
    cands[i].position = Eigen::Vector3f(T.translation().x(), T.translation().y(), floor_z);
    cands[i].yaw = std::atan2(fwd.y(), fwd.x());
  }
  const spatial::ViewSelection sel = spatial::select_views(table, cands, config.qa_views);
  if (sel.views.empty())
    throw std::invalid_argument("scene builder: none of the " + std::to_string(frames.size()) +
                                " views has depth in (0, " + std::to_string(config.coverage_range) + "] m");
  SceneViews sv;
  sv.coverage = sel.coverage;
  sv.floor_z = floor_z;
  sv.tsdf = std::make_shared<spatial::Tsdf>(corpus_tsdf_config(config.voxel_size));
  for (std::size_t k = 0; k < sel.indices.size(); ++k) {
    const auto i = static_cast<std::size_t>(sel.indices[k]);
    const SceneFrame& f = frames[i];
    sv.tsdf->integrate(f.depth, f.rgb, f.intrinsics, f.T_world_cam);
    tasks::LabelledView lv;
    cv::resize(f.rgb, lv.rgb, cv::Size(config.view_px, config.view_px), 0, 0, cv::INTER_AREA);
    lv.label = static_cast<int>(k) + 1;
    lv.position_world = cands[i].position;
    lv.yaw = cands[i].yaw;
    sv.views.push_back(lv);
    sv.poses.push_back(f.T_world_cam);
    sv.frame_indices.push_back(sel.indices[k]);
  }
  // The map spans what the chosen views fused (a robot's upload has no mesh to take bounds from).
  const auto [lo, hi] = sv.tsdf->bounds();
  if (!(hi.x() > lo.x() && hi.y() > lo.y()))
    throw std::invalid_argument("scene builder: the " + std::to_string(sv.views.size()) +
                                " selected views fused no surface (TSDF bounds are empty)");
  sv.scene_min = lo.head<2>();
  sv.scene_max = hi.head<2>();
  return sv;
}

std::vector<SceneFrame> render_candidate_frames(const spatial::Simulator& sim, const StaticConfig& config,
                                                std::vector<cv::Mat>* instance) {
  config.validate();
  spatial::CandidateConfig cc;
  cc.spacing = config.candidate_spacing;
  cc.yaws = config.candidate_yaws;
  cc.camera_height = sim.config().camera_height;
  const auto cands = spatial::candidate_views(sim.navgrid(), cc);
  if (cands.empty()) throw std::runtime_error("no candidate views on the navigation grid");
  const auto intr = spatial::CameraIntrinsics::from_hfov(config.render_px, config.render_px, config.hfov_deg);
  std::vector<Eigen::Isometry3f> poses;
  for (const auto& c : cands) poses.push_back(c.T_world_cam);
  std::vector<spatial::RgbdFrame> rendered = sim.renderer().render(poses, intr);
  std::vector<SceneFrame> frames(rendered.size());
  if (instance) instance->clear();
  for (std::size_t i = 0; i < rendered.size(); ++i) {
    frames[i].rgb = rendered[i].rgb;
    frames[i].depth = rendered[i].depth;
    frames[i].intrinsics = spatial::intrinsics_from(intr);
    frames[i].T_world_cam = poses[i];
    if (instance) instance->push_back(rendered[i].instance);
  }
  return frames;
}

SceneViews select_scene_views(const spatial::Scene& scene, const spatial::Simulator& sim, const StaticConfig& config) {
  try {
    std::vector<cv::Mat> instance;
    const std::vector<SceneFrame> frames = render_candidate_frames(sim, config, &instance);
    SceneViews sv = build_scene_views(frames, config, sim.navgrid().floor_z());
    for (int i : sv.frame_indices) sv.instance.push_back(instance[static_cast<std::size_t>(i)]);
    return sv;
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument("scene " + scene.id + ": " + e.what());
  } catch (const std::runtime_error& e) {
    throw std::runtime_error("scene " + scene.id + ": " + e.what());
  }
}

tasks::MapImage scene_map(const SceneViews& sv, int num_views, const std::optional<tasks::WorldBox>& target,
                          const StaticConfig& config) {
  std::vector<tasks::LabelledView> views(sv.views.begin(), sv.views.begin() + num_views);
  spatial::MapStyle st;
  st.size_px = config.map_px;
  return tasks::render_scene_map(*sv.tsdf, sv.scene_min, sv.scene_max, sv.floor_z,
                                 tasks::map_spec(views, config.map_variant), st, target);
}

float bearing(const Eigen::Vector2f& p, float yaw, const Eigen::Vector2f& c) {
  const Eigen::Vector2f d = c - p;
  return spatial::wrap_angle(std::atan2(d.y(), d.x()) - yaw);
}

std::string sector_of(float b, bool* ambiguous) {
  const float a = std::abs(b) / kDeg;
  if (ambiguous) *ambiguous = std::abs(a - 45.0f) < 15.0f || std::abs(a - 135.0f) < 15.0f;
  if (a < 45.0f) return "front";
  if (a > 135.0f) return "behind";
  return b > 0 ? "left" : "right";
}

// ---- ScanQA-like -------------------------------------------------------------------------------

namespace {

std::vector<Question> qa_pool(const spatial::Scene& scene) {
  std::vector<Question> pool;
  std::set<std::string> categories;
  for (const auto& o : scene.objects) categories.insert(o.category);
  for (const auto& o : scene.objects) {
    const auto ref = unique_reference(scene, o.id);
    if (!ref) continue;
    // Colour: only when the reference does not already say it.
    if (!ref->uses_colour && !colour_of(o).empty()) {
      Question q;
      q.type = "colour";
      const std::string r = "the " + ref->phrase;
      q.phrasings = {"What colour is " + r + "?", "What is the colour of " + r + "?",
                     "Which colour does " + r + " have?", "Tell me the colour of " + r + "."};
      q.answers = {colour_of(o), "it is " + colour_of(o)};
      if (o.colours.size() > 1 && o.colours[1] != o.colours[0])
        q.answers.push_back(o.colours[0] + " and " + o.colours[1]);
      q.meta = {{"object_ids", {o.id}}};
      pool.push_back(q);
    }
    // Location: only when the reference does not name the room.
    if (!ref->uses_room && o.room_id >= 0) {
      Question q;
      q.type = "location";
      const std::string r = "the " + ref->phrase;
      q.phrasings = {"Where is " + r + "?", "In which room is " + r + "?", "Which room has " + r + " in it?",
                     "Where can I find " + r + "?"};
      const std::string room = room_type(scene, o.room_id);
      q.answers = {"in the " + room, room, "the " + room};
      q.meta = {{"object_ids", {o.id}}, {"room_id", o.room_id}};
      pool.push_back(q);
    }
    // Relation: the nearest other object in the same room, if clearly nearest (by footprint gap).
    const spatial::ObjectInfo* best = nullptr;
    float d1 = 1e9f, d2 = 1e9f;
    for (const auto& p : scene.objects) {
      if (p.id == o.id || p.room_id != o.room_id) continue;
      const float d = (centre_xy(p) - centre_xy(o)).norm();
      if (d < d1) {
        d2 = d1;
        d1 = d;
        best = &p;
      } else if (d < d2) {
        d2 = d;
      }
    }
    if (best && best->category != o.category && d1 < 2.0f && d2 > d1 + 0.6f) {
      Question q;
      q.type = "relation";
      const std::string r = "the " + ref->phrase;
      q.phrasings = {"What is next to " + r + "?", "What is closest to " + r + "?",
                     "Which object stands beside " + r + "?", "What is near " + r + "?"};
      q.answers = {"the " + with_colour(*best), best->category, "a " + best->category};
      q.meta = {{"object_ids", {o.id, best->id}}, {"distance", d1}, {"second_distance", d2}};
      pool.push_back(q);
    }
  }
  // Counts, in the apartment and per uniquely named room, and existence questions.
  for (const auto& c : categories) {
    int total = 0;
    for (const auto& o : scene.objects) total += o.category == c;
    Question q;
    q.type = "count";
    q.phrasings = {"How many " + plural(c) + " are there in the apartment?",
                   "How many " + plural(c) + " does this home have?", "Count the " + plural(c) + " in the scene.",
                   "What is the number of " + plural(c) + " here?"};
    q.answers = {number_word(total), std::to_string(total)};
    q.meta = {{"category", c}, {"room_id", -1}};
    pool.push_back(q);
    for (const auto& room : scene.rooms) {
      if (!room_type_unique(scene, room.id)) continue;
      int n = 0;
      for (const auto& o : scene.objects) n += o.category == c && o.room_id == room.id;
      Question e;
      e.type = "exists";
      e.phrasings = {"Is there a " + c + " in the " + room.type + "?", "Does the " + room.type + " have a " + c + "?",
                     "Can I find a " + c + " in the " + room.type + "?"};
      e.answers = n > 0 ? std::vector<std::string>{"yes", "yes, there is"} : std::vector<std::string>{"no", "no, there is not"};
      e.meta = {{"category", c}, {"room_id", room.id}};
      pool.push_back(e);
      if (n == 0) continue;
      Question r;
      r.type = "count";
      r.phrasings = {"How many " + plural(c) + " are in the " + room.type + "?",
                     "How many " + plural(c) + " can you see in the " + room.type + "?",
                     "What is the number of " + plural(c) + " in the " + room.type + "?"};
      r.answers = {number_word(n), std::to_string(n)};
      r.meta = {{"category", c}, {"room_id", room.id}};
      pool.push_back(r);
    }
  }
  return pool;
}

}  // namespace

int make_qa_examples(const spatial::Scene& scene, const SceneViews& sv, const tasks::MapImage& map,
                     const StaticConfig& config, const std::string& split, int count, std::mt19937_64& rng,
                     const std::function<void(Example&&)>& sink) {
  (void)config;  // QA uses all selected views; the config is part of the signature for symmetry
  const std::vector<Question> pool = qa_pool(scene);
  if (pool.empty()) return 0;
  // Types are drawn uniformly first, so the many count/exists items do not crowd out the others.
  std::map<std::string, std::vector<std::size_t>> by_type;
  for (std::size_t i = 0; i < pool.size(); ++i) by_type[pool[i].type].push_back(i);
  std::vector<std::string> types;
  for (const auto& [t, v] : by_type) types.push_back(t);
  const int n = std::max(count, 0);
  for (int i = 0; i < n; ++i) {
    const auto& idx = by_type[pick_of(rng, types)];
    const Question& q = pool[pick_of(rng, idx)];
    Example ex = base_example(tasks::TaskKind::qa, scene, sv, static_cast<int>(sv.views.size()), map, split,
                              scene.id + "/qa/" + std::to_string(i));
    ex.question = pick_of(rng, q.phrasings);
    ex.answers = q.answers;
    ex.meta = q.meta;
    ex.meta["type"] = q.type;
    sink(std::move(ex));
  }
  return n;
}

// ---- SQA3D-like ------------------------------------------------------------------------------------

namespace {

struct Situation {
  Eigen::Vector2f p;
  float yaw;
  int anchor, facing, room;
  std::string text;
};

std::optional<Situation> draw_situation(const spatial::Scene& scene, const spatial::NavGrid& grid,
                                        std::mt19937_64& rng) {
  for (int attempt = 0; attempt < 50; ++attempt) {
    const auto& a = pick_of(rng, scene.objects);
    const auto ra = unique_reference(scene, a.id);
    if (!ra) continue;
    const auto p = grid.snap(centre_xy(a));
    if (!p || footprint_distance(a, *p) > 0.7f) continue;
    const spatial::Room* room = scene.room_at(*p, 0);
    if (!room) continue;
    std::vector<const spatial::ObjectInfo*> facing;
    for (const auto& b : scene.objects) {
      const float d = (centre_xy(b) - *p).norm();
      if (b.id != a.id && b.room_id == room->id && d > 1.0f && d < 6.0f && unique_reference(scene, b.id))
        facing.push_back(&b);
    }
    if (facing.empty()) continue;
    const auto* b = facing[pick(rng, facing.size())];
    Situation s;
    s.p = *p;
    const Eigen::Vector2f d = centre_xy(*b) - *p;
    s.yaw = std::atan2(d.y(), d.x());
    s.anchor = a.id;
    s.facing = b->id;
    s.room = room->id;
    const std::string A = "the " + ra->phrase, B = "the " + unique_reference(scene, b->id)->phrase;
    s.text = pick_of(rng, std::vector<std::string>{
                              "I am standing next to " + A + ", facing " + B + ".",
                              "I'm by " + A + " and looking at " + B + ".",
                              "Standing beside " + A + ", I face " + B + ".",
                              "I am next to " + A + " with " + B + " in front of me."});
    return s;
  }
  return std::nullopt;
}

struct Seen {
  const spatial::ObjectInfo* o;
  float bearing;
  float dist;
  std::string sector;
  bool ambiguous;
};

}  // namespace

int make_situated_examples(const spatial::Scene& scene, const spatial::NavGrid& grid, const SceneViews& sv,
                           const tasks::MapImage& map, const StaticConfig& config, const std::string& split,
                           int count, std::mt19937_64& rng, const std::function<void(Example&&)>& sink) {
  (void)config;
  int made = 0;
  // Kinds take turns (direction, count, colour); a kind that keeps failing (ambiguous layouts)
  // passes its turn after 40 draws, so the easy count questions do not crowd out the others.
  int kind = static_cast<int>(pick(rng, 3)), kind_failures = 0;
  for (int attempt = 0; made < count && attempt < 60 * count + 50; ++attempt) {
    if (kind_failures >= 40) {
      kind = (kind + 1) % 3;
      kind_failures = 0;
    }
    ++kind_failures;
    const auto sit = draw_situation(scene, grid, rng);
    if (!sit) continue;
    std::vector<Seen> seen;
    for (const auto& o : scene.objects) {
      if (o.id == sit->anchor || o.room_id != sit->room) continue;
      Seen s{&o, bearing(sit->p, sit->yaw, centre_xy(o)), (centre_xy(o) - sit->p).norm(), "", false};
      s.sector = sector_of(s.bearing, &s.ambiguous);
      seen.push_back(s);
    }
    std::sort(seen.begin(), seen.end(), [](const Seen& a, const Seen& b) { return a.dist < b.dist; });
    Question q;
    const std::string sector =
        pick_of(rng, std::vector<std::string>{"left", "right", "behind", "front"});
    if (kind == 0) {
      // Nearest object in a sector; no ambiguous object may be nearer (it could be the answer).
      const Seen* hit = nullptr;
      bool blocked = false;
      for (const auto& s : seen) {
        if (s.ambiguous) { blocked = true; break; }
        if (s.sector == sector) { hit = &s; break; }
      }
      if (blocked || !hit || (sector == "front" && hit->o->id == sit->facing)) continue;
      const std::string where = sector == "left"    ? "on my left"
                                : sector == "right" ? "on my right"
                                : sector == "behind" ? "behind me"
                                                     : "in front of me";
      q.type = "direction";
      q.phrasings = {"What is the closest thing " + where + "?", "What is nearest " + where + "?",
                     "Which object is closest " + where + "?"};
      q.answers = {hit->o->category, "the " + with_colour(*hit->o), "a " + hit->o->category};
      q.meta = {{"object_ids", {hit->o->id}}, {"sector", sector}};
    } else if (kind == 1) {
      // How many of a category are in front of me (half-plane |b| < 90 deg), away from the edge.
      const auto& cat = pick_of(rng, seen).o->category;
      int n = 0;
      bool edge = false;
      for (const auto& s : seen) {
        if (s.o->category != cat) continue;
        if (std::abs(std::abs(s.bearing) - kPi / 2) < 10.0f * kDeg) edge = true;
        n += std::abs(s.bearing) < kPi / 2;
      }
      if (edge) continue;
      q.type = "count_front";
      q.phrasings = {"How many " + plural(cat) + " are in front of me in this room?",
                     "How many " + plural(cat) + " can I see ahead of me in this room?",
                     "Count the " + plural(cat) + " in front of me in this room."};
      q.answers = {number_word(n), std::to_string(n)};
      q.meta = {{"category", cat}, {"object_ids", json::array()}};
    } else {
      // Colour of the only object of a category in a sector (clear of the boundaries).
      std::map<std::string, std::vector<const Seen*>> in_sector;
      bool any_ambiguous = false;
      for (const auto& s : seen) {
        any_ambiguous |= s.ambiguous;
        if (s.sector == sector) in_sector[s.o->category].push_back(&s);
      }
      if (any_ambiguous || in_sector.empty()) continue;
      std::vector<const Seen*> singles;
      for (const auto& [c, v] : in_sector)
        if (v.size() == 1 && !colour_of(*v[0]->o).empty()) {
          int cat_total = 0;  // the category must appear elsewhere too, else "the X" alone would do
          for (const auto& s : seen) cat_total += s.o->category == c;
          if (cat_total >= 1) singles.push_back(v[0]);
        }
      if (singles.empty()) continue;
      const Seen* s = singles[pick(rng, singles.size())];
      const std::string where = sector == "left"    ? "on my left"
                                : sector == "right" ? "on my right"
                                : sector == "behind" ? "behind me"
                                                     : "in front of me";
      q.type = "colour";
      q.phrasings = {"What colour is the " + s->o->category + " " + where + "?",
                     "Which colour does the " + s->o->category + " " + where + " have?"};
      q.answers = {colour_of(*s->o), "it is " + colour_of(*s->o)};
      q.meta = {{"object_ids", {s->o->id}}, {"sector", sector}, {"category", s->o->category}};
    }
    Example ex = base_example(tasks::TaskKind::situated_qa, scene, sv, static_cast<int>(sv.views.size()), map, split,
                              scene.id + "/sqa/" + std::to_string(made));
    ex.situation = sit->text;
    ex.question = pick_of(rng, q.phrasings);
    ex.answers = q.answers;
    ex.meta = q.meta;
    ex.meta["type"] = q.type;
    ex.meta["position"] = {sit->p.x(), sit->p.y()};
    ex.meta["yaw"] = sit->yaw;
    ex.meta["anchor_object"] = sit->anchor;
    ex.meta["facing_object"] = sit->facing;
    ex.meta["room_id"] = sit->room;
    sink(std::move(ex));
    ++made;
    kind = (kind + 1) % 3;
    kind_failures = 0;
  }
  return made;
}

// ---- ScanRefer-like --------------------------------------------------------------------------------

int make_grounding_examples(const spatial::Scene& scene, const SceneViews& sv, const tasks::MapImage& map,
                            const StaticConfig& config, const std::string& split, int count, std::mt19937_64& rng,
                            const std::function<void(Example&&)>& sink) {
  const int nv = std::min(config.grounding_views, static_cast<int>(sv.views.size()));
  std::vector<cv::Mat> inst(sv.instance.begin(), sv.instance.begin() + nv);
  struct Target {
    const spatial::ObjectInfo* o;
    ObjectRef ref;
    int view;
    std::vector<int> distractors;
  };
  std::vector<Target> targets;
  for (const auto& o : scene.objects) {
    std::vector<int> d;
    for (const auto& p : scene.objects)
      if (p.id != o.id && p.category == o.category) d.push_back(p.id);
    if (d.empty()) continue;  // ScanRefer: the target has same-category distractors
    const auto ref = unique_reference(scene, o.id);
    if (!ref) continue;
    const int v = tasks::first_visible_view(inst, o.id, config.min_visible_pixels);
    if (v < 0) continue;
    targets.push_back({&o, *ref, v, d});
  }
  // Target maps, once per target object. A box hidden under the location labels (small objects on
  // small maps) leaves m* equal to the input map: such targets are dropped, m* must show the box.
  std::map<int, cv::Mat> target_maps;
  std::vector<Target> shown;
  for (const auto& t : targets) {
    cv::Mat m = scene_map(sv, nv, tasks::WorldBox{t.o->box_min, t.o->box_max}, config).rgb;
    if (cv::norm(m, map.rgb, cv::NORM_INF) == 0) continue;
    target_maps.emplace(t.o->id, m);
    shown.push_back(t);
  }
  targets.swap(shown);
  if (targets.empty()) return 0;
  for (int i = 0; i < count; ++i) {
    const Target& t = targets[pick(rng, targets.size())];
    const tasks::WorldBox wb{t.o->box_min, t.o->box_max};
    Example ex = base_example(tasks::TaskKind::grounding, scene, sv, nv, map, split,
                              scene.id + "/ground/" + std::to_string(i));
    // Description: the unique reference, rewritten, plus (sometimes) what stands next to it.
    const std::string r = t.ref.phrase;
    std::string d = pick_of(rng, std::vector<std::string>{"the " + r, "find the " + r, "the " + r + " in this apartment",
                                                          "it is the " + r});
    const spatial::ObjectInfo* near = nullptr;
    float dn = 1e9f;
    for (const auto& p : scene.objects) {
      const float dd = (centre_xy(p) - centre_xy(*t.o)).norm();
      if (p.id != t.o->id && p.room_id == t.o->room_id && p.category != t.o->category && dd < dn) {
        dn = dd;
        near = &p;
      }
    }
    if (near && dn < 2.0f && uniform01(rng) < 0.5f) d += ", next to the " + near->category;
    if (uniform01(rng) < 0.4f) d += ". " + pick_of(rng, std::vector<std::string>{"It looks like ", "It is "}) +
                                    t.o->description;
    ex.description = d + ".";
    ex.description[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(ex.description[0])));
    ex.box = tasks::world_box_to_camera(wb, sv.poses[static_cast<std::size_t>(t.view)], t.view + 1);
    ex.target_map = target_maps.at(t.o->id);
    ex.meta = {{"object_id", t.o->id},
               {"world_box", {{"min", {wb.min.x(), wb.min.y(), wb.min.z()}}, {"max", {wb.max.x(), wb.max.y(), wb.max.z()}}}},
               {"distractors", t.distractors},
               {"first_view_index", t.view},
               {"visible_pixels", tasks::visible_pixels(inst[static_cast<std::size_t>(t.view)], t.o->id)}};
    sink(std::move(ex));
  }
  return count;
}

}  // namespace insightmap::data
