// insightmap-ablate: several checkpoints through the harness -> the paper's ablation tables.
#include "insightmap/eval/ablation.hpp"
#include "insightmap/eval/harness.hpp"
#include "insightmap/eval/report.hpp"

#include <CLI/CLI.hpp>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>

namespace ie = insightmap::eval;

int main(int argc, char** argv) {
  CLI::App app{"insightmap-ablate: each checkpoint over the same R2R-style navigation episodes, then the "
               "ablation tables A1-A3, B1-B3, C0-C4 (markdown + JSON)"};
  std::string list, out, split = "val_unseen", scene_seeds, task_config;
  ie::HarnessConfig cfg;
  cfg.tasks = {insightmap::tasks::TaskKind::navigation};
  cfg.figure_episodes = 1;
  app.add_option("--checkpoints", list, "NAME=DIR,... (names A1..A3, B1..B3, C0..C4 pick the table)")->required();
  app.add_option("--out", out, "output directory: ablation.md, ablation.json and one report per checkpoint")->required();
  app.add_option("--split", split, "train | val_seen | val_unseen (default val_unseen)");
  app.add_option("--episodes", cfg.episodes, "navigation episodes per checkpoint (bounded mode)")->check(CLI::NonNegativeNumber);
  app.add_option("--scenes", cfg.scenes, "scenes of the split")->check(CLI::PositiveNumber);
  app.add_option("--scene-seeds", scene_seeds, "A-B: freshly generated scenes instead of a split");
  app.add_option("--threads", cfg.threads, "scenes evaluated in parallel")->check(CLI::Range(1, 256));
  app.add_option("--seed", cfg.seed, "benchmark seed");
  bool reuse = false;
  app.add_flag("--reuse", reuse,
               "take OUT/NAME/metrics.json from an earlier run with the same options instead of evaluating again "
               "(resumes an interrupted sweep; its checkpoint must be the same directory)");
  app.add_option("--max-steps", cfg.max_low_steps, "low-level step limit per episode (VLN-CE: 500)")->check(CLI::PositiveNumber);
  app.add_option("--task-config", task_config, "TaskConfig JSON used for every checkpoint without trainer_state.json");
  CLI11_PARSE(app, argc, argv);
  try {
    cfg.split = split;
    if (!scene_seeds.empty()) cfg.scene_seeds = ie::parse_scene_seeds(scene_seeds);
    const auto entries = ie::parse_checkpoint_list(list);
    std::vector<ie::AblationRun> runs;
    // One checkpoint may fill several cells (A3 = B3 = C4): the same episodes give the same result,
    // so each directory is evaluated once.
    std::map<std::string, nlohmann::json> done;
    for (const auto& [name, dir] : entries) {
      ie::LoadedModel model(dir, task_config);
      const std::string key = std::filesystem::weakly_canonical(dir).string();
      if (auto it = done.find(key); it != done.end()) {
        std::cerr << "== " << name << " (" << dir << "): same checkpoint as an earlier entry\n";
        runs.push_back({name, dir, it->second, model.train_state});
        continue;
      }
      const std::filesystem::path earlier = std::filesystem::path(out) / name / "metrics.json";
      if (reuse && std::filesystem::exists(earlier)) {
        std::ifstream in(earlier);
        nlohmann::json m;
        try {
          in >> m;
        } catch (const std::exception& e) {
          throw std::runtime_error(earlier.string() + " is not valid JSON: " + e.what());
        }
        const std::string was = m.value("meta", nlohmann::json::object()).value("checkpoint", std::string());
        if (std::filesystem::weakly_canonical(was).string() != key)
          throw std::runtime_error(earlier.string() + " was made for checkpoint '" + was + "', not '" + dir + "'");
        std::cerr << "== " << name << " (" << dir << "): reusing " << earlier.string() << "\n";
        done[key] = m;
        runs.push_back({name, dir, m, model.train_state});
        continue;
      }
      ie::HarnessConfig c = cfg;
      ie::apply_checkpoint_settings(model, c);
      std::cerr << "== " << name << " (" << dir << ")\n";
      const ie::HarnessResult r = ie::run_harness(c, &model, [](const std::string& s) { std::cerr << s << "\n"; });
      ie::write_report(r, (std::filesystem::path(out) / name).string());
      done[key] = r.metrics;
      runs.push_back({name, dir, r.metrics, model.train_state});
    }
    const nlohmann::json tables = ie::ablation_json(runs, cfg.split_label());
    const std::string md = ie::ablation_markdown(tables);
    std::filesystem::create_directories(out);
    ie::write_text_file((std::filesystem::path(out) / "ablation.json").string(), tables.dump(1) + "\n");
    ie::write_text_file((std::filesystem::path(out) / "ablation.md").string(), md);
    std::cout << md;
  } catch (const std::exception& e) {
    std::cerr << "insightmap-ablate: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
