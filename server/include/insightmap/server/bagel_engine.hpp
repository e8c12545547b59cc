// The real model engine of insightmapd: a BAGEL checkpoint (model/bagel.hpp) served through the
// shared task code, so the server sees exactly the contexts the corpus trained on:
//   layout     tasks::layout_navigation / layout_qa / layout_situated_qa / layout_grounding
//   prefix     tasks::prefix_hash keys it; tasks::prefill_segments(0, prefix_end) builds it once
//   request    a copy of the prefix KvCache, the rest prefilled segment by segment
//   decode     greedy, model::decode_step_batch over every decoding sequence at once
//   parse      tasks::parse_macro_action / answer_from_output / parse_grounding + camera_box_to_world
//   imagine    the navigation context + the action text, model::generate_image, VAE decode
#pragma once

#include "insightmap/server/engine.hpp"

#include <cstdint>
#include <memory>
#include <string>

namespace insightmap::server {

struct BagelEngineOptions {
  // TaskConfig JSON (tasks/config.hpp). Empty: <checkpoint>/task.json, else trainer_state.json's
  // train_config.task, else the defaults; then tasks::task_config_for_model().
  std::string task_config;
  int flow_steps = 10;        // Euler steps of imagine's map generation
  std::uint64_t seed = 0;     // imagine's initial noise
  // Weights decoding reads: "f32" (the checkpoint's values) or "bf16" (copies at half the bytes,
  // about twice as fast per decoded token; model/decoder.hpp DecodeWeights).
  std::string decode_weights = "f32";
};

// Loads <dir>/config.json + model.safetensors (Bagel::load), tokenizer.json and ae.safetensors.
// Throws std::runtime_error naming the directory and the file that is missing or bad.
std::unique_ptr<Engine> make_bagel_engine(const std::string& checkpoint_dir, const BagelEngineOptions& options = {});

// Writes a randomly initialised checkpoint to `dir` (created; files written whole): weights from
// Bagel::init_random(seed) and Vae::init_random, a byte-level BPE of the model's vocab_size trained
// with model::train_bpe on the task prompt strings (tasks/layout.hpp prompts, action and box texts)
// with the config's special tokens last, and task.json: the default TaskConfig with every image size
// shrunk to fit the model's position tables. Throws std::runtime_error naming the bad file.
void write_random_checkpoint(const std::string& model_config_json, const std::string& dir, std::uint64_t seed = 1);

}  // namespace insightmap::server
