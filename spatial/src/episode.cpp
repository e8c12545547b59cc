#include "insightmap/spatial/episode.hpp"

#include "insightmap/foundation/json_integer.hpp"

#include <nlohmann/json.hpp>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <sstream>
#include <stdexcept>

namespace insightmap::spatial {

namespace {
constexpr float kPi = 3.14159265358979f;

bool ends_with(const std::string& s, const std::string& suf) {
  return s.size() >= suf.size() && s.compare(s.size() - suf.size(), suf.size(), suf) == 0;
}

std::string read_all(const std::string& path) {
  if (ends_with(path, ".gz")) {
    gzFile f = gzopen(path.c_str(), "rb");
    if (!f) throw std::runtime_error("cannot open episodes '" + path + "'");
    std::string out;
    char buf[1 << 16];
    int n;
    while ((n = gzread(f, buf, sizeof buf)) > 0) out.append(buf, static_cast<std::size_t>(n));
    int err = 0;
    const char* msg = gzerror(f, &err);
    const bool bad = n < 0 || (err != Z_OK && err != Z_STREAM_END);
    const std::string m = msg ? msg : "";
    gzclose(f);
    if (bad) throw std::runtime_error("episodes '" + path + "': gzip error: " + m);
    return out;
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open episodes '" + path + "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Eigen::Vector3f vec3(const nlohmann::json& j, const std::string& what) {
  if (!j.is_array() || j.size() != 3) throw std::runtime_error(what + " must be an array of 3 numbers");
  return {j.at(0).get<float>(), j.at(1).get<float>(), j.at(2).get<float>()};
}

nlohmann::json arr(const Eigen::Vector3f& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); }

std::uint64_t fnv1a(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) { h ^= c; h *= 1099511628211ull; }
  return h;
}

float distance_to_box(const Eigen::Vector2f& p, const ObjectInfo& o) {
  const Eigen::Vector2f q = p.cwiseMax(o.box_min.head<2>()).cwiseMin(o.box_max.head<2>());
  return (p - q).norm();
}

// "Leave the bedroom, go through the hallway, enter the kitchen, pass the red chair with black legs
// and stop next to the white fridge with a black handle." Rooms are those the path crosses, in
// order; the landmark is the object (not the goal) closest to the middle part of the path.
std::string route_instruction(const Scene& scene, const std::vector<Eigen::Vector2f>& path, const ObjectInfo& goal,
                              std::uint64_t variant) {
  std::vector<const Room*> rooms;
  for (const auto& p : path) {
    const Room* r = scene.room_at(p);
    if (r && (rooms.empty() || rooms.back() != r)) rooms.push_back(r);
  }
  const ObjectInfo* landmark = nullptr;
  const Room* landmark_room = nullptr;
  float best = 0.8f;  // metres from the path
  for (std::size_t i = path.size() * 3 / 10; i < path.size() * 7 / 10; ++i) {
    const Room* here = scene.room_at(path[i]);
    for (const auto& o : scene.objects) {
      // Only objects in the room the agent walks through (not behind the wall).
      if (o.id == goal.id || !here || o.room_id != here->id) continue;
      const float d = distance_to_box(path[i], o);
      if (d < best) { best = d; landmark = &o; landmark_room = here; }
    }
  }
  // A goal described like another object of the scene also gets its room.
  std::string target = goal.description;
  for (const auto& o : scene.objects) {
    if (o.id != goal.id && o.description == goal.description) {
      if (const Room* r = scene.find_room(goal.room_id)) target += " in the " + r->type;
      break;
    }
  }
  static const char* kLeave[] = {"Leave", "Walk out of", "Exit"};
  static const char* kStop[] = {"stop next to", "wait by", "stop in front of"};
  // The landmark is mentioned right after the room it stands in, so the clauses follow the walk.
  std::string text;
  auto pass = [&](const Room* r) {
    if (landmark && r == landmark_room) {
      text += ", pass " + landmark->description;
      landmark = nullptr;
    }
  };
  if (rooms.size() <= 1) {
    text = std::string(variant % 2 ? "Walk across the " : "Move through the ") + (rooms.empty() ? "apartment" : rooms[0]->type);
    if (landmark) text += ", pass " + landmark->description;
  } else {
    text = std::string(kLeave[variant % 3]) + " the " + rooms.front()->type;
    pass(rooms.front());
    for (std::size_t i = 1; i + 1 < rooms.size(); ++i) {
      text += ", go through the " + rooms[i]->type;
      pass(rooms[i]);
    }
    text += ", enter the " + rooms.back()->type;
    pass(rooms.back());
  }
  text += std::string(" and ") + kStop[(variant / 3) % 3] + " " + target + ".";
  return text;
}

// An integer field, checked first: nlohmann's get<int>() of 1e300 is a static_cast out of range
// (undefined behaviour), and of 2.5 silently 2.
template <class Int>
Int whole_number(const nlohmann::json& v, const char* what) {
  constexpr auto lo = std::numeric_limits<Int>::min();
  constexpr auto hi = std::numeric_limits<Int>::max();
  const bool ok = foundation::fits_integer<Int>(v) && v.is_number();
  if (!ok)
    throw std::runtime_error(std::string(what) + " = " + v.dump() + " is not an integer in [" + std::to_string(lo) +
                             ", " + std::to_string(hi) + "]");
  return v.is_number_float() ? static_cast<Int>(v.get<double>()) : v.get<Int>();
}

}  // namespace

Eigen::Vector3f habitat_from_world(const Eigen::Vector3f& p) { return {p.x(), p.z(), -p.y()}; }
Eigen::Vector3f world_from_habitat(const Eigen::Vector3f& h) { return {h.x(), -h.z(), h.y()}; }

Eigen::Quaternionf habitat_rotation_from_yaw(float yaw) {
  return Eigen::Quaternionf(Eigen::AngleAxisf(yaw - 0.5f * kPi, Eigen::Vector3f::UnitY()));
}

float yaw_from_habitat_rotation(const Eigen::Quaternionf& q) {
  const Eigen::Vector3f f = world_from_habitat(q.normalized() * Eigen::Vector3f(0, 0, -1));
  return std::atan2(f.y(), f.x());
}

std::vector<Episode> read_episodes(const std::string& path) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_all(path));
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error("episodes '" + path + "': " + e.what());
  }
  const nlohmann::json& list = j.is_array() ? j : j.contains("episodes") ? j.at("episodes") : j;
  if (!list.is_array()) throw std::runtime_error("episodes '" + path + "': no \"episodes\" array");
  std::vector<Episode> out;
  out.reserve(list.size());
  for (std::size_t i = 0; i < list.size(); ++i) {
    const auto& e = list[i];
    try {
      Episode ep;
      const auto& id = e.at("episode_id");
      ep.episode_id = id.is_string() ? id.get<std::string>() : std::to_string(whole_number<long long>(id, "episode_id"));
      ep.trajectory_id = e.contains("trajectory_id") ? whole_number<int>(e.at("trajectory_id"), "trajectory_id") : 0;
      ep.scene_id = e.at("scene_id").get<std::string>();
      ep.start_position = world_from_habitat(vec3(e.at("start_position"), "start_position"));
      const auto& r = e.at("start_rotation");
      if (!r.is_array() || r.size() != 4) throw std::runtime_error("start_rotation must be [x, y, z, w]");
      const Eigen::Quaternionf q(r.at(3).get<float>(), r.at(0).get<float>(), r.at(1).get<float>(), r.at(2).get<float>());
      if (!(q.norm() > 1e-6f)) throw std::runtime_error("start_rotation is a zero quaternion");
      ep.start_yaw = yaw_from_habitat_rotation(q);
      for (const auto& g : e.at("goals")) {
        EpisodeGoal goal;
        goal.position = world_from_habitat(vec3(g.at("position"), "goals[].position"));
        goal.radius = g.value("radius", 3.0f);
        ep.goals.push_back(goal);
      }
      if (ep.goals.empty()) throw std::runtime_error("goals is empty");
      if (e.contains("reference_path")) {
        for (const auto& p : e.at("reference_path")) ep.reference_path.push_back(world_from_habitat(vec3(p, "reference_path[]")));
      }
      if (e.contains("info")) ep.geodesic_distance = e.at("info").value("geodesic_distance", 0.0f);
      const auto& ins = e.at("instruction");
      ep.instruction_text = ins.at("instruction_text").get<std::string>();
      if (ins.contains("instruction_tokens")) {
        const auto& tokens = ins.at("instruction_tokens");
        if (!tokens.is_array()) throw std::runtime_error("instruction_tokens is not an array");
        for (const auto& t : tokens) ep.instruction_tokens.push_back(whole_number<int>(t, "instruction_tokens[]"));
      }
      out.push_back(std::move(ep));
    } catch (const std::exception& ex) {
      throw std::runtime_error("episodes '" + path + "': episode " + std::to_string(i) + ": " + ex.what());
    }
  }
  return out;
}

void write_episodes(const std::string& path, const std::vector<Episode>& episodes) {
  nlohmann::json list = nlohmann::json::array();
  for (const auto& ep : episodes) {
    const Eigen::Quaternionf q = habitat_rotation_from_yaw(ep.start_yaw);
    nlohmann::json goals = nlohmann::json::array();
    for (const auto& g : ep.goals) goals.push_back({{"position", arr(habitat_from_world(g.position))}, {"radius", g.radius}});
    nlohmann::json ref = nlohmann::json::array();
    for (const auto& p : ep.reference_path) ref.push_back(arr(habitat_from_world(p)));
    nlohmann::json ins = {{"instruction_text", ep.instruction_text}};
    if (!ep.instruction_tokens.empty()) ins["instruction_tokens"] = ep.instruction_tokens;
    list.push_back({{"episode_id", ep.episode_id},
                    {"trajectory_id", ep.trajectory_id},
                    {"scene_id", ep.scene_id},
                    {"start_position", arr(habitat_from_world(ep.start_position))},
                    {"start_rotation", {q.x(), q.y(), q.z(), q.w()}},
                    {"goals", goals},
                    {"reference_path", ref},
                    {"info", {{"geodesic_distance", ep.geodesic_distance}}},
                    {"instruction", ins}});
  }
  const std::string text = nlohmann::json({{"episodes", list}}).dump() + "\n";
  const std::string tmp = path + ".tmp";
  if (ends_with(path, ".gz")) {
    gzFile f = gzopen(tmp.c_str(), "wb");
    if (!f) throw std::runtime_error("cannot write '" + tmp + "'");
    const int n = gzwrite(f, text.data(), static_cast<unsigned>(text.size()));
    const int rc = gzclose(f);
    if (n != static_cast<int>(text.size()) || rc != Z_OK) {
      std::remove(tmp.c_str());
      throw std::runtime_error("gzip write failed for '" + tmp + "'");
    }
  } else {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) throw std::runtime_error("cannot write '" + tmp + "'");
    out << text;
    if (!out.flush()) throw std::runtime_error("write failed for '" + tmp + "'");
  }
  std::filesystem::rename(tmp, path);
}

void EpisodeGenConfig::validate() const {
  if (!(min_geodesic >= 0.0f && max_geodesic > min_geodesic))
    throw std::invalid_argument("episode geodesic range [" + std::to_string(min_geodesic) + ", " +
                                std::to_string(max_geodesic) + "] is empty");
  if (!(goal_radius > 0.0f)) throw std::invalid_argument("episode goal_radius " + std::to_string(goal_radius) + " must be > 0");
  if (!(min_clearance >= 0.0f)) throw std::invalid_argument("episode min_clearance must be >= 0");
  if (max_attempts <= 0) throw std::invalid_argument("episode max_attempts must be > 0");
}

std::vector<Episode> generate_episodes(const Scene& scene, const NavGrid& grid, Split split, std::uint64_t episode_seed,
                                       int count, const EpisodeGenConfig& cfg) {
  cfg.validate();
  if (count < 0) throw std::invalid_argument("episode count " + std::to_string(count) + " must be >= 0");
  // Distinct streams per split make val_seen episodes differ from train episodes on the same scene.
  std::mt19937_64 rng(fnv1a(scene.id) ^ (episode_seed * 0x9E3779B97F4A7C15ull) ^
                      (static_cast<std::uint64_t>(split) + 1) * 0xD1B54A32D192ED03ull);
  auto u01 = [&] { return static_cast<double>(rng() >> 11) * (1.0 / 9007199254740992.0); };
  int ncomp = 0;
  const std::vector<int> label = grid.components(&ncomp);
  if (ncomp == 0) throw std::runtime_error("scene '" + scene.id + "' has no navigable space");
  std::vector<int> sizes(static_cast<std::size_t>(ncomp), 0);
  for (int l : label) if (l >= 0) ++sizes[static_cast<std::size_t>(l)];
  const int main = static_cast<int>(std::max_element(sizes.begin(), sizes.end()) - sizes.begin());
  const float clear = cfg.min_clearance;  // clearance beyond the dilation by the agent radius
  std::vector<int> cells;
  for (int j = 0; j < grid.height(); ++j)
    for (int i = 0; i < grid.width(); ++i)
      if (label[grid.index(i, j)] == main && grid.clearance_at(grid.centre_of(i, j)) >= clear) cells.push_back(static_cast<int>(grid.index(i, j)));
  if (cells.empty()) throw std::runtime_error("scene '" + scene.id + "' has no cell with clearance " + std::to_string(clear));
  // Goal candidates: for each object, the clear cell of the main component nearest to its box.
  struct GoalCand { const ObjectInfo* obj; Eigen::Vector2f p; };
  std::vector<GoalCand> goals;
  for (const auto& o : scene.objects) {
    float best = 1.0f;  // within 1 m of the object's footprint
    std::optional<Eigen::Vector2f> bp;
    for (int id : cells) {
      const Eigen::Vector2f c = grid.centre_of(id % grid.width(), id / grid.width());
      const Eigen::Vector2f q = c.cwiseMax(o.box_min.head<2>()).cwiseMin(o.box_max.head<2>());
      const float d = (c - q).norm();
      if (d < best) { best = d; bp = c; }
    }
    if (bp) goals.push_back({&o, *bp});
  }
  if (goals.empty()) throw std::runtime_error("scene '" + scene.id + "' has no reachable object to use as a goal");
  std::map<int, std::vector<float>> fields;
  std::vector<Episode> out;
  for (int n = 0; n < count; ++n) {
    bool ok = false;
    for (int attempt = 0; attempt < cfg.max_attempts && !ok; ++attempt) {
      const std::size_t gi = static_cast<std::size_t>(rng() % goals.size());
      const GoalCand& g = goals[gi];
      auto it = fields.find(static_cast<int>(gi));
      if (it == fields.end()) it = fields.emplace(static_cast<int>(gi), grid.distance_field(g.p)).first;
      const int sid = cells[static_cast<std::size_t>(rng() % cells.size())];
      const float d = it->second[static_cast<std::size_t>(sid)];
      if (!(d >= cfg.min_geodesic && d <= cfg.max_geodesic)) continue;
      const Eigen::Vector2f s = grid.centre_of(sid % grid.width(), sid / grid.width());
      Episode ep;
      ep.episode_id = scene.id + "_" + split_name(split) + "_" + std::to_string(n);
      ep.trajectory_id = n;
      ep.scene_id = scene.id;
      ep.start_position = Eigen::Vector3f(s.x(), s.y(), grid.floor_z());
      ep.start_yaw = static_cast<float>(u01() * 2.0 * kPi - kPi);
      ep.goals.push_back({Eigen::Vector3f(g.p.x(), g.p.y(), grid.floor_z()), cfg.goal_radius});
      ep.geodesic_distance = d;
      // Reference path: the grid path resampled every 0.5 m of arc length, ends included.
      const auto path = grid.shortest_path(s, g.p);
      float acc = 0.0f;
      ep.reference_path.push_back(ep.start_position);
      for (std::size_t k = 1; k < path.size(); ++k) {
        acc += (path[k] - path[k - 1]).norm();
        if (acc >= 0.5f || k + 1 == path.size()) {
          ep.reference_path.emplace_back(path[k].x(), path[k].y(), grid.floor_z());
          acc = 0.0f;
        }
      }
      ep.instruction_text = route_instruction(scene, path, *g.obj, rng());
      out.push_back(std::move(ep));
      ok = true;
    }
    if (!ok) {
      throw std::runtime_error("scene '" + scene.id + "': no episode with geodesic distance in [" +
                               std::to_string(cfg.min_geodesic) + ", " + std::to_string(cfg.max_geodesic) +
                               "] m after " + std::to_string(cfg.max_attempts) + " attempts");
    }
  }
  return out;
}

}  // namespace insightmap::spatial
