#pragma once
// Training checkpoints. A checkpoint is a directory that is also a servable model directory:
//   config.json, model.safetensors (Bagel::save), ae.safetensors (the frozen VAE), tokenizer.json,
// plus what --resume needs:
//   optimizer.safetensors  AdamW moments "exp_avg", "exp_avg_sq" (F32, ParamStore arena layout)
//   trainer_state.json     {"format": "insightmap-train-state", "version": 1, "stage", "stage_step",
//                           "global_step", "optimizer_step", "stream": {"position", "taken"},
//                           "stages_done", "train_config", "files": {name: {"bytes", "fnv1a64"}}}
// Every file is written into "<dir>.tmp-<pid>" and the directory is renamed into place, so a
// checkpoint directory is whole or absent. load_train_state() recomputes every file's size and
// FNV-1a hash and refuses a corrupt checkpoint, naming the file.

#include "insightmap/train/mixture.hpp"

#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace insightmap::train {

struct CheckpointError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct TrainState {
  std::string stage;              // the stage in progress: "vae", "nav", "dagger", "joint", "done"
  int stage_step = 0;             // optimiser steps done in that stage
  long global_step = 0;           // optimiser steps done over all stages
  int optimizer_step = 0;         // AdamW t
  StreamState stream;             // mixture position of the stage in progress
  std::vector<std::string> stages_done;
  nlohmann::json train_config;    // TrainConfig::to_json() of the run
  nlohmann::json extra = nlohmann::json::object();  // e.g. the DAgger aggregate's location
};

// Writes a checkpoint: `write_files(tmp_dir)` writes the model files into the temporary directory,
// then the optimiser moments and trainer_state.json (with the hashes of every file) are added and
// the directory renamed to `dir` (an existing `dir` is replaced). Throws CheckpointError.
void save_checkpoint(const std::string& dir, const TrainState& state, const std::vector<float>& exp_avg,
                     const std::vector<float>& exp_avg_sq, const std::function<void(const std::string&)>& write_files);

struct LoadedCheckpoint {
  TrainState state;
  std::vector<float> exp_avg, exp_avg_sq;
};
// Reads and verifies trainer_state.json and the hashes; loads the optimiser moments. Throws
// CheckpointError naming the directory and the file that is missing, truncated or corrupt.
LoadedCheckpoint load_checkpoint(const std::string& dir);

// The newest checkpoint of an output directory (OUTPUT/checkpoints/latest names it); "" if none.
std::string latest_checkpoint(const std::string& output_dir);
// Records `dir` as the latest (atomically), deletes step checkpoints beyond the newest `keep`, and
// removes what a killed process's save left in OUTPUT/checkpoints (its `.tmp-<pid>` copy; its
// `.old-<pid>` copy once the replacement is in place).
void mark_latest(const std::string& output_dir, const std::string& dir, int keep);

}  // namespace insightmap::train
