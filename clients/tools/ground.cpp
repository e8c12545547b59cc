// insightmap-ground: 3-D grounding queries through insightmapd (docs/clients.md). Reads
// ScanRefer-format queries, optionally with proposals, writes the predicted world boxes and
// Acc@0.25 / Acc@0.5 (raw and proposal-refined) against the scene's object boxes.
#include "insightmap/clients/client.hpp"
#include "insightmap/clients/scenes.hpp"
#include "insightmap/clients/stats.hpp"
#include "insightmap/data/public_formats.hpp"
#include "insightmap/eval/ground.hpp"
#include "insightmap/eval/score_io.hpp"
#include "insightmap/spatial/procedural.hpp"

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <fstream>
#include <iostream>

namespace {
namespace ie = insightmap::eval;

ie::Box3 box_of(const nlohmann::json& a, const std::string& where) {
  if (!a.is_array() || a.size() != 6) throw std::invalid_argument(where + ": a box is [cx, cy, cz, sx, sy, sz]");
  for (const auto& v : a)
    if (!v.is_number()) throw std::invalid_argument(where + ": box values must be numbers");
  return {a[0].get<double>(), a[1].get<double>(), a[2].get<double>(),
          a[3].get<double>(), a[4].get<double>(), a[5].get<double>()};
}
nlohmann::json json_of(const ie::Box3& b) { return {b.cx, b.cy, b.cz, b.sx, b.sy, b.sz}; }
ie::Box3 from_wire(const insightmap::wire::Box3& b) {
  return {b.center()[0], b.center()[1], b.center()[2], b.size()[0], b.size()[1], b.size()[2]};
}
}  // namespace

int main(int argc, char** argv) {
  namespace ic = insightmap::clients;
  CLI::App app{"insightmap-ground: ScanRefer-format grounding queries through the server; boxes and Acc@k"};
  ic::ClientOptions co;
  co.name = "ground";
  std::string input, output, scene, proposals_path;
  ic::SceneViewsConfig views;
  int timeout_ms = 60000, limit = 0;
  app.add_option("--input", input, "ScanRefer-format queries (.json / .json.gz)")->required();
  app.add_option("--out", output, "predictions: the queries with pred_box / refined_box / iou")->required();
  app.add_option("--scene", scene, "procedural:SEED: views rendered here and uploaded; its objects are the truth")
      ->required();
  app.add_option("--proposals", proposals_path,
                 "JSON {\"<object_id>/<ann_id>\" or \"*\": [[cx,cy,cz,sx,sy,sz], ...]} (world, metres)");
  app.add_option("--views", views.views, "views rendered for the scene")->check(CLI::Range(1, 256));
  app.add_option("--view-size", views.width, "rendered view size (px, square)")->check(CLI::Range(16, 1024));
  app.add_option("--limit", limit, "only the first N queries (bounded mode; 0 = all)")->check(CLI::NonNegativeNumber);
  app.add_option("--domain", co.domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--qos", co.qos, "QoS set: localhost | robot_wifi");
  app.add_option("--security-dir", co.security_dir,
                 "DDS Security: this client's identity folder of scripts/dds-security-keys (docs/security.md)");
  app.add_option("--timeout-ms", timeout_ms, "per-attempt reply timeout")->check(CLI::PositiveNumber);
  CLI11_PARSE(app, argc, argv);
  try {
    views.height = views.width;
    co.timeout = std::chrono::milliseconds(timeout_ms);
    auto items = insightmap::data::read_scanrefer(input);
    if (limit > 0 && static_cast<std::size_t>(limit) < items.size()) items.resize(static_cast<std::size_t>(limit));
    if (items.empty()) throw std::invalid_argument("input: " + input + " has no queries");
    nlohmann::json proposals = nlohmann::json::object();
    if (!proposals_path.empty()) {
      proposals = ie::read_json_file(proposals_path);
      if (!proposals.is_object()) throw std::invalid_argument("proposals: " + proposals_path + " is not a JSON object");
    }
    const auto world = insightmap::spatial::generate_apartment(ic::parse_procedural_scene(scene));
    const auto truth = ic::object_boxes(world);
    for (std::size_t i = 0; i < items.size(); ++i)
      if (!truth.count(items[i].object_id))
        throw std::invalid_argument("input item " + std::to_string(i) + ": object_id " +
                                    std::to_string(items[i].object_id) + " is not an object of " + scene);
    ic::Client client(co);
    client.connect();
    client.wait_ready(std::chrono::seconds(180));  // the server answers handshakes while loading a model
    const std::string scene_id = client.upload_scene(ic::render_scene_views(world, views)).scene_id();
    nlohmann::json out = nlohmann::json::array();
    std::vector<ie::GroundItem> scored;
    for (std::size_t i = 0; i < items.size(); ++i) {
      const auto& it = items[i];
      const auto gt = truth.find(it.object_id);  // present: checked above
      const std::string key = std::to_string(it.object_id) + "/" + std::to_string(it.ann_id);
      std::vector<ie::Box3> props;
      const nlohmann::json* pj = proposals.contains(key) ? &proposals[key] : proposals.contains("*") ? &proposals["*"] : nullptr;
      std::vector<insightmap::wire::Box3> wprops;
      if (pj) {
        if (!pj->is_array()) throw std::invalid_argument("proposals[" + key + "]: not a list of boxes");
        for (const auto& b : *pj) {
          props.push_back(box_of(b, "proposals[" + key + "]"));
          insightmap::wire::Box3 w;
          w.center({static_cast<float>(props.back().cx), static_cast<float>(props.back().cy),
                    static_cast<float>(props.back().cz)});
          w.size({static_cast<float>(props.back().sx), static_cast<float>(props.back().sy),
                  static_cast<float>(props.back().sz)});
          wprops.push_back(w);
        }
      }
      const auto g = client.ground(scene_id, it.description, wprops);
      ie::GroundItem gi{from_wire(g.box_world()), gt->second, props};
      const auto res = ie::evaluate_ground_item(gi);
      scored.push_back(gi);
      out.push_back({{"scene_id", it.scene_id},
                     {"object_id", std::to_string(it.object_id)},
                     {"object_name", it.object_name},
                     {"ann_id", std::to_string(it.ann_id)},
                     {"description", it.description},
                     {"pred_box", json_of(gi.pred)},
                     {"refined_box", json_of(res.refined_index >= 0 ? props[static_cast<std::size_t>(res.refined_index)]
                                                                    : gi.pred)},
                     {"gt_box", json_of(gi.gt)},
                     {"iou", res.iou_raw},
                     {"iou_refined", res.iou_refined},
                     {"box_text", g.box_text()}});
    }
    const auto rep = ie::evaluate_grounding(scored);
    ic::write_file_atomic(output, out.dump(2) + "\n");
    std::printf("%zu boxes -> %s\nAcc@0.25 %.4f  Acc@0.5 %.4f  (refined: Acc@0.25 %.4f  Acc@0.5 %.4f)\n", items.size(),
                output.c_str(), rep.acc25_raw, rep.acc50_raw, rep.acc25_refined, rep.acc50_refined);
  } catch (const std::exception& e) {
    std::cerr << "insightmap-ground: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
