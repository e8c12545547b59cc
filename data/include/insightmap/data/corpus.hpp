#pragma once
// The corpus builder behind `insightmap-data build`: scenes -> navigation + static examples ->
// shards + manifest (format: shard.hpp, docs/data.md).
//
// Determinism: every scene's examples depend only on (seed, scene seed, config), never on the
// number of workers or on timing: scene s gets its own generator seeded from (seed, s) and writes
// its own shard "shard-<s, 6 digits>.imshard"; the manifest lists shards in scene order.
// Mixture: examples are split over scenes as evenly as possible (the first scenes take the
// remainder), and each scene's share into nav / qa / sqa / ground by the fractions below.

#include "insightmap/data/navigation.hpp"
#include "insightmap/data/static_tasks.hpp"

#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <map>
#include <ostream>
#include <string>
#include <vector>

namespace insightmap::data {

struct CorpusConfig {
  std::uint64_t seed = 1;
  std::uint64_t scene_first = 0;   // procedural scene seeds, inclusive range
  std::uint64_t scene_last = 9;
  std::size_t examples = 1000;     // total
  double nav_fraction = 0.65;      // navigation share; the rest is static
  double qa_weight = 0.45;         // static share split qa : sqa : ground by these weights
  double sqa_weight = 0.25;
  double ground_weight = 0.30;
  int workers = 2;                 // scenes generated in parallel (std::thread, one scene each)
  int png_compression = 3;
  bool progress = true;            // progress bar with ETA on the stream given to build_corpus
  NavConfig nav;
  StaticConfig statics;
  // Throws std::invalid_argument naming the bad field and value.
  void validate() const;
  nlohmann::json to_json() const;  // written into the manifest under "config"
};

// The file a checkpoint trained by insightmap-train carries: its corpus' CorpusConfig::to_json(),
// so evaluation and serving build inputs exactly as the training examples were built.
inline constexpr const char* kCheckpointCorpusFile = "corpus.json";

// Applies the input settings recorded in `corpus_config` (CorpusConfig::to_json(): the manifest's
// "config" or a checkpoint's corpus.json) onto `nav` and `statics`: every present nav/static field
// that shapes the model's inputs (image and map sizes, extents, history, voxel sizes, map variant,
// episode lengths). Returns the fields taken, as "nav.view_px", ...; throws std::invalid_argument
// naming a field of the wrong type. Validates both configs afterwards.
std::vector<std::string> apply_corpus_settings(const nlohmann::json& corpus_config, NavConfig& nav,
                                               StaticConfig& statics);
// The expert settings as corpus.json records them ("nav.expert": kind, stop_distance and lookahead
// in metres, dead_band_deg, face_tolerance_deg) and back; from_json starts from the kind's
// defaults and throws std::invalid_argument naming an unknown key or a bad value.
nlohmann::json expert_json(const spatial::ExpertConfig& expert);
spatial::ExpertConfig expert_from_json(const nlohmann::json& j);
// The JSON file at `path`, or null when it does not exist; throws std::runtime_error naming the
// path when it exists but is not valid JSON.
nlohmann::json read_json_or_null(const std::string& path);
// read_json_or_null(DIR/corpus.json).
nlohmann::json read_checkpoint_corpus(const std::string& checkpoint_dir);

struct SceneQuota {
  std::uint64_t scene_seed = 0;
  int nav = 0, qa = 0, sqa = 0, ground = 0;
  int total() const { return nav + qa + sqa + ground; }
};
std::vector<SceneQuota> plan_quotas(const CorpusConfig& config);

// Per-task counts actually produced (a scene that cannot offer a question kind fills its quota
// with the other static kinds, then with navigation).
using TaskCounts = std::map<std::string, std::size_t>;

// Generates one scene's examples in order (ground, sqa, qa, then nav) and hands each to
// sink. progress(n) is called after every example. Returns the counts.
TaskCounts generate_scene(const SceneQuota& quota, const CorpusConfig& config,
                          const std::function<void(Example&&)>& sink,
                          const std::function<void()>& progress = nullptr);

struct BuildReport {
  TaskCounts counts;
  std::size_t examples = 0;
  std::uint64_t bytes = 0;     // shard bytes on disk
  double seconds = 0.0;        // wall clock
};

// Builds the corpus into out_dir (created; existing shards of the same names are replaced, each
// atomically; the manifest is written last). Progress and per-task counts go to `log` if given.
// Throws std::runtime_error naming the scene on a generation error (no manifest is written then).
BuildReport build_corpus(const CorpusConfig& config, const std::string& out_dir, std::ostream* log);

}  // namespace insightmap::data
