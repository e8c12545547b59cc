// insightmap-qa: batch question answering over one scene through insightmapd (docs/clients.md).
// Reads ScanQA-format questions, asks each (batch priority), writes the predictions in the same
// format (each item with "answers": [prediction]) and scores them with eval/ against the input's
// answers (LEO pipeline and raw).
#include "insightmap/clients/client.hpp"
#include "insightmap/clients/scenes.hpp"
#include "insightmap/clients/stats.hpp"
#include "insightmap/data/public_formats.hpp"
#include "insightmap/eval/qa.hpp"
#include "insightmap/eval/score_io.hpp"
#include "insightmap/spatial/procedural.hpp"

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>

int main(int argc, char** argv) {
  namespace ic = insightmap::clients;
  namespace ie = insightmap::eval;
  CLI::App app{"insightmap-qa: batch QA over a scene (ScanQA-format JSON in and out), scored with eval/"};
  ic::ClientOptions co;
  co.name = "qa";
  std::string input, output, scene, score_json, situation;
  ic::SceneViewsConfig views;
  int timeout_ms = 60000, limit = 0;
  app.add_option("--input", input, "ScanQA-format questions (.json / .json.gz)")->required();
  app.add_option("--out", output, "predictions, ScanQA format")->required();
  app.add_option("--scene", scene,
                 "procedural:SEED (views rendered here and uploaded) or server:NAME (a scene the server builds)")
      ->required();
  app.add_option("--views", views.views, "views rendered for a procedural scene")->check(CLI::Range(1, 256));
  app.add_option("--view-size", views.width, "rendered view size (px, square)")->check(CLI::Range(16, 1024));
  app.add_option("--situation", situation, "situation text for situated QA (same for every question)");
  app.add_option("--limit", limit, "answer only the first N questions (bounded mode; 0 = all)")->check(CLI::NonNegativeNumber);
  app.add_option("--score-json", score_json, "write the scores (insightmap-score qa format)");
  app.add_option("--domain", co.domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--qos", co.qos, "QoS set: localhost | robot_wifi");
  app.add_option("--security-dir", co.security_dir,
                 "DDS Security: this client's identity folder of scripts/dds-security-keys (docs/security.md)");
  app.add_option("--timeout-ms", timeout_ms, "per-attempt reply timeout")->check(CLI::PositiveNumber);
  CLI11_PARSE(app, argc, argv);
  try {
    views.height = views.width;
    co.timeout = std::chrono::milliseconds(timeout_ms);
    auto items = insightmap::data::read_scanqa(input);
    if (limit > 0 && static_cast<std::size_t>(limit) < items.size()) items.resize(static_cast<std::size_t>(limit));
    if (items.empty()) throw std::invalid_argument("input: " + input + " has no questions");
    ic::Client client(co);
    client.connect();
    client.wait_ready(std::chrono::seconds(180));  // the server answers handshakes while loading a model
    std::string scene_id;
    if (scene.rfind("server:", 0) == 0) {
      scene_id = client.upload_scene(scene.substr(7)).scene_id();
    } else {
      const auto world = insightmap::spatial::generate_apartment(ic::parse_procedural_scene(scene));
      scene_id = client.upload_scene(ic::render_scene_views(world, views)).scene_id();
    }
    nlohmann::json out = nlohmann::json::array();
    std::vector<ie::QaReference> refs;
    std::vector<ie::QaPrediction> preds;
    std::vector<double> ms;
    for (const auto& it : items) {
      ic::CallStats st;
      const std::string answer = client.qa(scene_id, it.question, situation, nullptr, &st).answer();
      ms.push_back(st.round_trip_ms);
      out.push_back({{"scene_id", it.scene_id},
                     {"question_id", it.question_id},
                     {"question", it.question},
                     {"answers", nlohmann::json::array({answer})},
                     {"object_ids", it.object_ids},
                     {"object_names", it.object_names}});
      if (!it.answers.empty()) {
        refs.push_back({it.question_id, it.answers});
        preds.push_back({it.question_id, answer});
      }
    }
    ic::write_file_atomic(output, out.dump(2) + "\n");
    const auto lat = ic::summarize(ms);
    std::printf("%zu answers -> %s (scene %s); round trip p50 %.1f ms p99 %.1f ms\n", items.size(), output.c_str(),
                scene_id.c_str(), lat.p50, lat.p99);
    if (refs.empty()) {
      std::printf("no reference answers in the input (test split): not scored\n");
      return 0;
    }
    const ie::MeteorScorer meteor;
    nlohmann::json scores;
    for (auto pipeline : {ie::QaPipeline::kLeo, ie::QaPipeline::kRaw}) {
      const auto rep = ie::evaluate_qa(refs, preds, pipeline, meteor);
      std::printf("%s: EM %.4f  EM-R %.4f  BLEU-1 %.4f  BLEU-4 %.4f  ROUGE-L %.4f  METEOR %.4f  CIDEr %.4f (n=%zu)\n",
                  ie::pipeline_name(pipeline), rep.em, rep.em_refined, rep.bleu[0], rep.bleu[3], rep.rouge_l,
                  rep.meteor, rep.cider, rep.count);
      scores[ie::pipeline_name(pipeline)] = ie::qa_report_json(rep, false);
    }
    if (!score_json.empty()) ic::write_file_atomic(score_json, scores.dump(2) + "\n");
  } catch (const std::exception& e) {
    std::cerr << "insightmap-qa: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
