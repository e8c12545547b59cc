#pragma once
// A small synthetic corpus for the trainer's tests: navigation and QA examples with random
// pixels, valid for tasks::layout_* (labels 1..n, maps drawn 'full' with those labels), written
// with the real shard writer and manifest. Seconds to build, so unit tests need no simulator.
#include "insightmap/data/corpus.hpp"
#include "insightmap/data/shard.hpp"

#include <opencv2/core.hpp>

#include <filesystem>
#include <string>

namespace insightmap::train::fixtures {

inline cv::Mat noise_image(int side, std::uint64_t seed) {
  cv::Mat m(side, side, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  return m;
}

inline data::Example synthetic_example(std::size_t i, bool heldout) {
  data::Example ex;
  ex.id = "syn/" + std::to_string(i);
  ex.scene_id = "syn";
  ex.split = heldout ? "val_unseen" : "train";
  const int nviews = 1 + static_cast<int>(i % 2);
  for (int v = 0; v < nviews; ++v) {
    tasks::LabelledView lv;
    lv.rgb = noise_image(14, i * 31 + v);
    lv.label = v + 1;
    lv.position_world = Eigen::Vector3f(static_cast<float>(v), 0.5f, 0.f);
    ex.views.push_back(lv);
    ex.view_poses.push_back(Eigen::Isometry3f::Identity());
    ex.map.drawn_labels.push_back(v + 1);
  }
  ex.map.rgb = noise_image(16, i * 31 + 17);
  ex.map.variant = tasks::MapVariant::full;
  const char* colours[] = {"red", "blue", "green"};
  if (i % 3 != 2) {
    ex.task = tasks::TaskKind::navigation;
    ex.instruction = std::string("walk to the ") + colours[i % 3] + " chair";
    ex.current = noise_image(28, i * 31 + 23);
    ex.action = tasks::MacroAction{i % 2 ? spatial::Action::move_forward : spatial::Action::turn_left,
                                   1 + static_cast<int>(i % 3)};
    ex.target_map = noise_image(16, i * 31 + 29);
    // Four consecutive examples form an episode (the probes spread their states over episodes).
    ex.meta = {{"episode_id", "syn_ep" + std::to_string(i / 4)}, {"step", static_cast<int>(i % 4)}};
  } else {
    ex.task = tasks::TaskKind::qa;
    ex.question = "what colour is the chair?";
    ex.answers = {colours[(i / 3) % 3]};
  }
  return ex;
}

// `count` examples (every 8th held out) in one shard + manifest under `dir`.
inline void write_synthetic_corpus(const std::string& dir, std::size_t count) {
  std::filesystem::create_directories(dir);
  const std::string name = "shard-000000.imshard";
  data::ShardWriter w(dir + "/" + name);
  std::string index;
  for (std::size_t i = 0; i < count; ++i) {
    const auto ex = synthetic_example(i, i % 8 == 7);
    w.append(ex);
    index += data::task_code(ex.task);
  }
  w.finish();
  // Recorded like the builder's manifest, so checkpoints carry it as corpus.json.
  data::write_manifest(dir, {data::ShardSummary{name, count, index}}, {{"seed", 0}, {"config", data::CorpusConfig{}.to_json()}});
}

// A train config (JSON) for the micro model on that corpus: tiny sizes, every stage short.
inline nlohmann::json micro_train_config(const std::string& corpus, const std::string& output) {
  return {
      {"model_config", std::string(INSIGHTMAP_TEST_DATA) + "/train/model-micro.json"},
      {"output", output},
      {"seed", 3},
      {"tokenizer_vocab", 300},
      {"corpus", {{"dir", corpus}, {"build_if_missing", false}}},
      {"task",
       {{"max_history_views", 4}, {"vae_views", false}, {"current_vit", {28, 28}}, {"current_vae", {16, 16}},
        {"history_vit", {14, 14}}, {"history_vae", {16, 16}}, {"scene_vit", {14, 14}}, {"scene_vae", {16, 16}},
        {"map_vit", {28, 28}}, {"map_vae", {16, 16}}}},
      {"vae", {{"steps", 2}, {"batch", 2}, {"images", 8}}},
      {"optim", {{"lr", 1e-3}, {"warmup_steps", 2}}},
      {"batch", {{"accum", 2}, {"token_budget", 160}, {"max_examples", 4}}},
      {"nav", {{"steps", 3}}},
      {"joint", {{"steps", 3}}},
      {"checkpoint_every", 2},
      {"eval_every", 0},
      {"eval_examples", 2},
  };
}

}  // namespace insightmap::train::fixtures
