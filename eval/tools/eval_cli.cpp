// insightmap-eval: a checkpoint and/or the baselines over the embedded benchmark of a split (or of
// freshly generated scenes), writing a report directory (docs/eval-harness.md).
#include "insightmap/eval/harness.hpp"
#include "insightmap/eval/report.hpp"

#include "insightmap/tasks/context.hpp"

#include <CLI/CLI.hpp>

#include <iostream>
#include <memory>

namespace ie = insightmap::eval;

int main(int argc, char** argv) {
  CLI::App app{"insightmap-eval: closed-loop navigation, QA, situated QA and grounding on held-out scenes, "
               "with baselines; writes metrics.json, report.md, JSONL records and PNG figures"};
  std::string checkpoint, out, split = "val_unseen", scene_seeds, task_list = "nav,qa,sqa,ground", baselines,
                                task_config;
  ie::HarnessConfig cfg;
  app.add_option("--checkpoint", checkpoint, "checkpoint directory (config.json, model.safetensors, ae.safetensors, "
                                             "tokenizer.json); optional when only baselines run");
  app.add_option("--split", split, "train | val_seen | val_unseen (default val_unseen)");
  app.add_option("--out", out, "report directory (created)")->required();
  app.add_option("--episodes", cfg.episodes, "navigation episodes in all (bounded mode)")->check(CLI::NonNegativeNumber);
  app.add_option("--questions", cfg.questions, "questions per static task in all")->check(CLI::NonNegativeNumber);
  app.add_option("--scenes", cfg.scenes, "scenes of the split (default 4)")->check(CLI::PositiveNumber);
  app.add_option("--scene-seeds", scene_seeds, "A-B: evaluate on freshly generated scenes with these seeds instead of a split");
  app.add_option("--tasks", task_list, "comma list of nav, qa, sqa, ground");
  app.add_option("--episodes-from", cfg.episodes_from,
                 "corpus directory: navigate that corpus' own episodes on each scene (e.g. the training episodes, "
                 "with --scene-seeds of training scenes) instead of freshly drawn ones")
      ->check(CLI::ExistingDirectory);
  app.add_option("--baselines", baselines, std::string("comma list of ") + ie::kBaselineNames);
  app.add_option("--threads", cfg.threads, "scenes evaluated in parallel")->check(CLI::Range(1, 256));
  app.add_option("--seed", cfg.seed, "benchmark seed (episodes, questions, random policies)");
  app.add_option("--figures", cfg.figure_episodes, "episodes drawn as Fig.-4 trajectories per policy")->check(CLI::NonNegativeNumber);
  app.add_option("--task-config", task_config, "TaskConfig JSON for the checkpoint (default: trainer_state.json's, else defaults)");
  app.add_option("--max-steps", cfg.max_low_steps, "low-level step limit per episode (VLN-CE: 500)")->check(CLI::PositiveNumber);
  app.add_option("--mfa-scenes", cfg.mfa_scenes, "train scenes whose answers give the MFA baseline")->check(CLI::PositiveNumber);
  std::string decode_weights = "f32";
  app.add_option("--decode-weights", decode_weights,
                 "f32 | bf16: weights the checkpoint's decoding reads (bf16: ~2x faster per token, outputs within "
                 "bfloat16 precision of f32's)");
  CLI11_PARSE(app, argc, argv);
  try {
    cfg.split = split;
    cfg.tasks = ie::parse_task_list(task_list);
    cfg.baselines = ie::parse_baseline_list(baselines);
    if (!scene_seeds.empty()) cfg.scene_seeds = ie::parse_scene_seeds(scene_seeds);
    if (checkpoint.empty() && cfg.baselines.empty())
      throw std::invalid_argument("nothing to evaluate: give --checkpoint DIR and/or --baselines LIST");
    std::unique_ptr<ie::LoadedModel> model;
    if (!checkpoint.empty()) {
      model = std::make_unique<ie::LoadedModel>(checkpoint, task_config);
      model->bagel.set_decode_weights(insightmap::model::parse_decode_weights(decode_weights));
      const auto applied = ie::apply_checkpoint_settings(*model, cfg);
      std::cerr << "checkpoint " << checkpoint << ": map variant " << insightmap::tasks::map_variant_name(model->task.map_variant)
                << ", " << applied.size() << " corpus settings from corpus.json\n";
    }
    cfg.validate();
    const ie::HarnessResult r = ie::run_harness(cfg, model.get(), [](const std::string& s) { std::cerr << s << "\n"; });
    const auto files = ie::write_report(r, out);
    std::cout << ie::report_markdown(r.metrics, "InsightMap evaluation") << "\n";
    std::cerr << "wrote " << files.size() << " files to " << out << " in " << r.seconds << " s\n";
  } catch (const std::exception& e) {
    std::cerr << "insightmap-eval: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
