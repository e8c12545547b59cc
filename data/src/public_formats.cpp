// Readers of R2R-CE / RxR-CE, ScanQA, SQA3D and ScanRefer files.
#include "insightmap/data/public_formats.hpp"

#include "insightmap/foundation/json_integer.hpp"

#include <nlohmann/json.hpp>
#include <zlib.h>

#include <cmath>
#include <cstdint>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>
#include <type_traits>

namespace insightmap::data {

namespace {

using json = nlohmann::json;

bool ends_with(const std::string& s, const std::string& suf) {
  return s.size() >= suf.size() && s.compare(s.size() - suf.size(), suf.size(), suf) == 0;
}

json parse_file(const std::string& path) {
  const std::string text = read_text_maybe_gz(path);
  try {
    return json::parse(text);
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ": not JSON: " + e.what());
  }
}

using foundation::fits_integer;

template <class Int>
void check_integer(const json& v, const char* key, const std::string& where) {
  if (!fits_integer<Int>(v))
    throw std::runtime_error(where + ": field \"" + key + "\" holds " + v.dump() + ", not an integer in [" +
                             std::to_string(std::numeric_limits<Int>::min()) + ", " +
                             std::to_string(std::numeric_limits<Int>::max()) + "]");
}

// Typed field access with the file, item and field in the message.
template <class T>
T get(const json& item, const char* key, const std::string& where) {
  auto it = item.find(key);
  if (it == item.end()) throw std::runtime_error(where + ": missing field \"" + key + "\"");
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) check_integer<T>(*it, key, where);
  if constexpr (std::is_same_v<T, std::vector<int>>)
    if (it->is_array())
      for (const json& v : *it) check_integer<int>(v, key, where);
  try {
    return it->get<T>();
  } catch (const json::exception&) {
    throw std::runtime_error(where + ": field \"" + key + "\" has the wrong type (" + it->type_name() + ")");
  }
}

// "34" or 34 -> 34 (ScanRefer writes ids as strings).
int int_field(const json& item, const char* key, const std::string& where) {
  auto it = item.find(key);
  if (it == item.end()) throw std::runtime_error(where + ": missing field \"" + key + "\"");
  if (it->is_number_integer()) {
    check_integer<int>(*it, key, where);
    return it->get<int>();
  }
  if (it->is_string()) {
    const std::string s = it->get<std::string>();
    std::size_t pos = 0;
    int v = 0;
    try {
      v = std::stoi(s, &pos);
    } catch (...) {
      pos = 0;
    }
    if (pos != s.size() || s.empty()) throw std::runtime_error(where + ": field \"" + key + "\" = '" + s + "' is not an integer");
    return v;
  }
  throw std::runtime_error(where + ": field \"" + key + "\" has the wrong type (" + it->type_name() + ")");
}

const json& array_of(const json& j, const char* key, const std::string& path) {
  if (key == nullptr) {
    if (!j.is_array()) throw std::runtime_error(path + ": top level is not a JSON array");
    return j;
  }
  auto it = j.find(key);
  if (!j.is_object() || it == j.end() || !it->is_array())
    throw std::runtime_error(path + ": no top-level \"" + std::string(key) + "\" array");
  return *it;
}

}  // namespace

std::string read_text_maybe_gz(const std::string& path) {
  if (!ends_with(path, ".gz")) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error("cannot open " + path);
    std::ostringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }
  gzFile f = gzopen(path.c_str(), "rb");
  if (!f) throw std::runtime_error("cannot open " + path);
  std::string out;
  char buf[1 << 16];
  int n;
  while ((n = gzread(f, buf, sizeof buf)) > 0) out.append(buf, static_cast<std::size_t>(n));
  const bool bad = n < 0;
  gzclose(f);
  if (bad) throw std::runtime_error(path + ": gzip stream is corrupt");
  return out;
}

std::vector<VlnEpisode> read_vln_episodes(const std::string& path) {
  const std::vector<spatial::Episode> eps = spatial::read_episodes(path);
  const json j = parse_file(path);
  const json& arr = array_of(j, "episodes", path);
  std::vector<VlnEpisode> out;
  for (std::size_t i = 0; i < eps.size(); ++i) {
    VlnEpisode v;
    v.episode = eps[i];
    if (i < arr.size() && arr[i].contains("instruction") && arr[i]["instruction"].is_object()) {
      const json& ins = arr[i]["instruction"];
      if (ins.contains("language") && ins["language"].is_string()) v.language = ins["language"];
      if (ins.contains("instruction_id"))
        v.instruction_id = ins["instruction_id"].is_string() ? ins["instruction_id"].get<std::string>()
                                                             : ins["instruction_id"].dump();
    }
    out.push_back(std::move(v));
  }
  return out;
}

std::vector<ScanQaItem> read_scanqa(const std::string& path) {
  const json j = parse_file(path);
  const json& arr = array_of(j, nullptr, path);
  std::vector<ScanQaItem> out;
  for (std::size_t i = 0; i < arr.size(); ++i) {
    const std::string where = path + " item " + std::to_string(i);
    const json& it = arr[i];
    ScanQaItem q;
    q.scene_id = get<std::string>(it, "scene_id", where);
    q.question_id = get<std::string>(it, "question_id", where);
    q.question = get<std::string>(it, "question", where);
    if (it.contains("answers")) q.answers = get<std::vector<std::string>>(it, "answers", where);
    if (it.contains("object_ids")) q.object_ids = get<std::vector<int>>(it, "object_ids", where);
    if (it.contains("object_names")) q.object_names = get<std::vector<std::string>>(it, "object_names", where);
    out.push_back(std::move(q));
  }
  return out;
}

std::vector<Sqa3dItem> read_sqa3d(const std::string& questions_path, const std::string& annotations_path) {
  const json qj = parse_file(questions_path), aj = parse_file(annotations_path);
  const json& qs = array_of(qj, "questions", questions_path);
  const json& as = array_of(aj, "annotations", annotations_path);
  std::map<std::int64_t, std::size_t> ann_of;
  for (std::size_t i = 0; i < as.size(); ++i) {
    const auto id = get<std::int64_t>(as[i], "question_id", annotations_path + " item " + std::to_string(i));
    if (!ann_of.emplace(id, i).second)
      throw std::runtime_error(annotations_path + ": question_id " + std::to_string(id) + " annotated twice");
  }
  std::vector<Sqa3dItem> out;
  for (std::size_t i = 0; i < qs.size(); ++i) {
    const std::string where = questions_path + " item " + std::to_string(i);
    Sqa3dItem s;
    s.scene_id = get<std::string>(qs[i], "scene_id", where);
    s.question_id = get<std::int64_t>(qs[i], "question_id", where);
    s.situation = get<std::string>(qs[i], "situation", where);
    s.question = get<std::string>(qs[i], "question", where);
    if (qs[i].contains("alternative_situation"))
      s.alternative_situations = get<std::vector<std::string>>(qs[i], "alternative_situation", where);
    auto it = ann_of.find(s.question_id);
    if (it == ann_of.end())
      throw std::runtime_error(annotations_path + ": no annotation for question_id " + std::to_string(s.question_id));
    const json& a = as[it->second];
    const std::string aw = annotations_path + " item " + std::to_string(it->second);
    for (const json& ans : get<json>(a, "answers", aw)) s.answers.push_back(get<std::string>(ans, "answer", aw));
    if (a.contains("answer_type")) s.answer_type = get<std::string>(a, "answer_type", aw);
    if (a.contains("question_type")) s.question_type = get<std::string>(a, "question_type", aw);
    const json pos = get<json>(a, "position", aw), rot = get<json>(a, "rotation", aw);
    s.position = {get<float>(pos, "x", aw), get<float>(pos, "y", aw), get<float>(pos, "z", aw)};
    s.rotation = Eigen::Quaternionf(get<float>(rot, "_w", aw), get<float>(rot, "_x", aw), get<float>(rot, "_y", aw),
                                    get<float>(rot, "_z", aw));
    ann_of.erase(it);
    out.push_back(std::move(s));
  }
  if (!ann_of.empty())
    throw std::runtime_error(annotations_path + ": question_id " + std::to_string(ann_of.begin()->first) +
                             " has no question in " + questions_path);
  return out;
}

std::vector<ScanReferItem> read_scanrefer(const std::string& path) {
  const json j = parse_file(path);
  const json& arr = array_of(j, nullptr, path);
  std::vector<ScanReferItem> out;
  for (std::size_t i = 0; i < arr.size(); ++i) {
    const std::string where = path + " item " + std::to_string(i);
    ScanReferItem r;
    r.scene_id = get<std::string>(arr[i], "scene_id", where);
    r.object_id = int_field(arr[i], "object_id", where);
    r.object_name = get<std::string>(arr[i], "object_name", where);
    r.ann_id = int_field(arr[i], "ann_id", where);
    r.description = get<std::string>(arr[i], "description", where);
    if (arr[i].contains("token")) r.tokens = get<std::vector<std::string>>(arr[i], "token", where);
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace insightmap::data
