#pragma once
// The ONE place where a task Context meets the backbone (model/packed.hpp, inference.hpp).
//
//   training:  Context(s) --to_sample/to_packed--> model::Sample / PackedBatch --> Bagel::forward_train
//   serving :  Context --prefill_segments(prefix)--> cached KvCache (once per scene / episode)
//              copy --prefill_segments(prefix_end, target_begin)--> generate_text --> parse_*()
//
// Segment -> split (README 5.9): Text -> Split::text(tokenizer ids, loss); VitImage ->
// Split::vit(patchify(rgb in [-1, 1])); VaeImage -> VAE encode -> pack_latent -> Split::vae_clean,
// or Split::vae_noised with noise ~ N(0, 1) and t = sample_flow_timestep(shift) when loss is set.
// The wrappers <|im_start|> / <|im_end|> / <|vision_start|> / <|vision_end|> come from
// BagelConfig::tokens; the tokenizer must give the same ids for those spellings (checked).

#include "insightmap/tasks/config.hpp"
#include "insightmap/tasks/context.hpp"

#include "insightmap/model/config.hpp"
#include "insightmap/model/kv_cache.hpp"
#include "insightmap/model/packed.hpp"
#include "insightmap/model/tokenizer.hpp"
#include "insightmap/model/vae.hpp"

#include <cstdint>
#include <random>
#include <vector>

namespace insightmap::model {
class Bagel;
}

namespace insightmap::tasks {

// Non-owning handles to what encodes segments. vae may be null for contexts without VAE images.
struct ModelInputs {
  const model::BagelConfig* config = nullptr;
  const model::Tokenizer* tokenizer = nullptr;
  const model::Vae* vae = nullptr;
};

struct AdapterOptions {
  std::uint64_t seed = 0;  // all randomness (VAE posterior eps, target noise, flow time) from it
  // true: VAE latents are the posterior mean (eps = 0), deterministic, for serving;
  // false: mean + sigma * eps as BAGEL's encoder samples (training).
  bool posterior_mean = false;
};

// Copies the model's patch size and latent stride into `base`, validates it, and checks every
// image size fits the model's position tables (vit_max_num_patch_per_side, max_latent_size).
// Throws std::invalid_argument naming the size and the table.
TaskConfig task_config_for_model(TaskConfig base, const model::BagelConfig& cfg);

// RGB8 (CV_8UC3) -> [3, H, W] float in [-1, 1] (x / 127.5 - 1), the normalisation BAGEL uses for
// both the ViT and the VAE.
std::vector<float> rgb_to_chw(const cv::Mat& rgb);

// Tokens of every segment as the backbone will see them (wrappers included): text n ids + 2,
// ViT (H/ps)(W/ps) + 2, VAE (H/ds)(W/ds) + 2 (ds = latent_downsample). For token budgets.
std::vector<int> segment_token_counts(const Context& c, const ModelInputs& in);

// The adapter: one Context -> one model::Sample, one split per segment in order.
// Throws std::invalid_argument (segment index and reason) on a size the model cannot take, a
// missing VAE for a VAE segment, or tokenizer special ids that differ from the config's.
model::Sample to_sample(const Context& c, const ModelInputs& in, const AdapterOptions& options = {});

// Several contexts -> one PackedBatch (model::pack), with each loss text segment's weight
// multiplied into its CE tokens' weights. Context i uses seed options.seed + i.
model::PackedBatch to_packed(const std::vector<const Context*>& contexts, const ModelInputs& in,
                             model::CeWeighting weighting, const AdapterOptions& options = {});

// Serving: feeds segments [begin, end) of `c` into `cache` in order, as ONE packed forward
// (model::prefill_packed of the wrapped text ids, ViT images and clean VAE latents): the cache
// equals prefill_text / prefill_vit / prefill_vae segment by segment up to float rounding. Noised target segments are refused (they are never context).
// Use (0, prefix_end) once per scene/episode and cache the result under prefix_hash(c); then, per
// request, copy it and feed (prefix_end, target_begin) before generate_text.
void prefill_segments(const model::Bagel& m, model::KvCache& cache, const Context& c, std::size_t begin,
                      std::size_t end, const ModelInputs& in, const AdapterOptions& options = {});

}  // namespace insightmap::tasks
