// insightmap-train --config configs/train/X.json [--resume DIR|latest] [--steps N] [--output DIR]
// Thin main: parses the command line, runs the Trainer, turns exceptions into a one-line reason
// and a non-zero exit. Under `mpirun -np N` every rank runs this; rank 0 writes files and logs.
#include "insightmap/train/dist.hpp"
#include "insightmap/train/trainer.hpp"

#include <CLI/CLI.hpp>

#include <iostream>

int main(int argc, char** argv) {
  using namespace insightmap::train;
  CLI::App app{"insightmap-train: trains the InsightMap model (stages vae, nav, dagger, joint) on a corpus"};
  std::string config_path, resume, output;
  long steps = -1;
  bool no_progress = false, print_config = false;
  app.add_option("--config", config_path, "training config (configs/train/*.json)")->required();
  app.add_option("--resume", resume, "continue from this checkpoint directory ('latest': OUTPUT/checkpoints/latest, or a fresh start when there is none)");
  app.add_option("--steps", steps, "bounded mode: stop after N optimiser steps (a checkpoint is written)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--output", output, "override the config's output directory");
  app.add_flag("--no-progress", no_progress, "no progress bar on stderr");
  app.add_flag("--print-config", print_config, "print the resolved config as JSON and exit");
  CLI11_PARSE(app, argc, argv);
  try {
    Dist& d = Dist::init(&argc, &argv);
    TrainConfig cfg = TrainConfig::load(config_path);
    if (!output.empty()) cfg.output = output;
    if (print_config) {
      std::cout << cfg.to_json().dump(2) << "\n";
      return 0;
    }
    if (resume == "latest") {
      // One command starts a run or continues it: with nothing to continue, the run starts fresh.
      resume = latest_checkpoint(cfg.output);
      if (resume.empty() && d.is_root())
        std::cerr << "--resume latest: no checkpoint under '" << cfg.output << "/checkpoints'; starting fresh\n";
    }
    RunOptions opt;
    opt.resume = resume;
    opt.max_steps = steps;
    opt.progress = !no_progress;
    static std::ostream null_stream(nullptr);
    std::ostream& log = d.is_root() ? std::cerr : null_stream;
    Trainer trainer(cfg, log, opt);
    const std::string last = trainer.run();
    if (d.is_root()) std::cout << last << "\n";
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "insightmap-train: " << e.what() << "\n";
    return 1;
  }
}
