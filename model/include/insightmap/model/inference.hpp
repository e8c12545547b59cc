// Inference with a KV cache (README 5.10), BAGEL's inference API in C++:
//   prefill_text / prefill_vit / prefill_vae  context chunks (forward_cache_update_text/vit/vae)
//   decode_step, generate_text                 incremental decoding (generate_text)
//   flow_velocity                              one velocity query, NOT cached (_forward_flow)
//   generate_image                             Euler steps with timestep shift and text/image CFG
//
// Every chunk is one forward over its new tokens only: each new token sees every cached token and
// the new tokens causally (text) or fully (images). Positions follow README 5.9: a text chunk of n
// tokens takes rope..rope+n-1 (rope += n); an image chunk (wrappers included) sits at rope
// (rope += 1). Experts: text and ViT tokens und, latent tokens gen.
//
// Serving: the functions take the model const and a caller-owned KvCache, so one thread can hold
// many caches (one per request) and run them in turn or batched (decode_step_batch). A scene
// prefix is shared by copying its cache (`KvCache c = scene;`) or by truncate() back to it.
#pragma once

#include "insightmap/model/bagel.hpp"
#include "insightmap/model/kv_cache.hpp"

#include <cstdint>
#include <random>
#include <string>
#include <vector>

namespace insightmap::model {

KvCache make_cache(const Bagel& m, int capacity = 256);

// Text chunk of exactly these token ids (BAGEL wraps a prompt as [<|im_start|>] + ids +
// [<|im_end|>]; wrap_text does that). Returns the logits (n, V) of every token of the chunk.
Mat prefill_text(const Bagel& m, KvCache& c, const std::vector<int>& token_ids);
std::vector<int> wrap_text(const Bagel& m, const std::vector<int>& ids);
// ViT image chunk: [<|vision_start|>, N ViT tokens, <|vision_end|>]. patches (N, 3*ps*ps) from
// patchify_image, position ids from vit_position_ids.
void prefill_vit(const Bagel& m, KvCache& c, const Mat& patches, const std::vector<int>& vit_pos_ids);
// Clean VAE image chunk (t = 0): [<|vision_start|>, gh*gw latent tokens, <|vision_end|>]; x0 tokens
// (gh*gw, p*p*Z) from pack_latent.
void prefill_vae(const Bagel& m, KvCache& c, const Mat& x0_tokens, int gh, int gw);

// One piece of a packed prefill: a text chunk (token ids exactly as prefill_text takes them), a
// ViT image (patches + position ids, as prefill_vit) or a clean VAE image (x0 tokens + latent grid,
// as prefill_vae).
struct PrefillPiece {
  enum class Kind { text, vit, vae };
  Kind kind = Kind::text;
  std::vector<int> ids;          // text
  Mat patches;                   // vit: (N, 3*ps*ps)
  std::vector<int> vit_pos_ids;  // vit: (N)
  Mat x0;                        // vae: (gh*gw, p*p*Z)
  int gh = 0, gw = 0;            // vae
  static PrefillPiece text(std::vector<int> ids);
  static PrefillPiece vit(Mat patches, std::vector<int> vit_pos_ids);
  static PrefillPiece vae(Mat x0, int gh, int gw);
};
// Prefills the pieces in order in ONE decoder forward (one GEMM per weight for all their tokens;
// one ViT pass for all ViT pieces, block-diagonal). Each token sees the committed cache, every
// earlier piece, and its own piece causally (text) or fully (images, wrappers included); positions
// and rope advance as prefill_text / prefill_vit / prefill_vae assign them, so the cache ends as
// calling those piece by piece leaves it, up to float rounding. Returns the final-norm hidden
// states of every new token in sequence order (wrapper tokens included), (total, H).
Mat prefill_packed(const Bagel& m, KvCache& c, const std::vector<PrefillPiece>& pieces);

// Feeds one token at position c.rope (rope += 1, cache += 1); returns its logits (V).
RowVec decode_step(const Bagel& m, KvCache& c, int token);
// One token for each of B distinct caches in one batched pass; returns logits (B, V).
Mat decode_step_batch(const Bagel& m, const std::vector<KvCache*>& caches, const std::vector<int>& tokens);

struct SamplingOptions {
  int max_new_tokens = 64;
  float temperature = 0.f;  // 0 = greedy (argmax)
  int top_k = 0;            // 0 = all tokens
  uint64_t seed = 0;        // RNG seed for temperature sampling
  bool stop_at_eos = true;  // stop once <|im_end|> was generated (it is included in `ids`)
};
struct GenerateResult {
  std::vector<int> ids;     // generated tokens (the <|im_end|> that stopped it included)
  std::vector<int> fed;     // tokens fed per step: <|im_start|> then the previous outputs
  std::vector<int> positions;
  Mat logits;               // (steps, V)
  bool hit_eos = false;
};
// BAGEL generate_text: the first query is <|im_start|> at c.rope; each step appends one token.
GenerateResult generate_text(const Bagel& m, KvCache& c, const SamplingOptions& opt);
// Picks a token from logits (greedy, or softmax(logits/temperature) restricted to the top-k).
int sample_token(const RowVec& logits, const SamplingOptions& opt, std::mt19937_64& rng);

// Velocity v (gh*gw, p*p*Z) = llm2vae(h) of the latent tokens of the query
// [<|vision_start|>, latents(x_t, t), <|vision_end|>] at position c.rope, attending fully to the
// cache and the query. The cache is not extended (its scratch rows are used).
Mat flow_velocity(const Bagel& m, KvCache& c, const Mat& x_t, float t, int gh, int gw);

// u = linspace(1, 0, n) (torch's float32 formula), t_i = s u_i / (1 + (s-1) u_i).
std::vector<float> euler_schedule(int num_timesteps, float shift);

// Classifier-free guidance as in BAGEL generate_image (applied when interval_lo < t <= interval_hi):
//   v_text = v_text_uncond + text_scale (v - v_text_uncond)
//   v_cfg  = img_scale > 1 ? v_img_uncond + img_scale (v_text - v_img_uncond) : v_text
// renorm "global": v_cfg *= clamp(|v| / |v_cfg|, renorm_min, 1) over the whole latent;
//        "channel": the same per token (norm over the p*p*Z values of a row);
//        "text_channel": v_text renormalised per token against v BEFORE the image guidance.
// (norms get +1e-8 in the denominator, as BAGEL does). text_scale <= 1 disables guidance.
struct CfgOptions {
  float text_scale = 1.f;
  float img_scale = 1.f;
  std::string renorm_type = "global";  // global | channel | text_channel
  float renorm_min = 0.f;
  float interval_lo = 0.f, interval_hi = 1.f;
};
Mat apply_cfg(const Mat& v, const Mat* v_text_uncond, const Mat* v_img_uncond, const CfgOptions& cfg);

struct ImageTrace {
  std::vector<float> schedule;
  std::vector<Mat> x;  // x before each step, and the final x
  std::vector<Mat> v;  // velocity (after CFG) at each step
};
// Euler integration x_{i+1} = x_i - v(x_i, t_i) (t_i - t_{i+1}) from init_noise (gh*gw, p*p*Z)
// at t = 1 to t = 0 in num_timesteps-1 steps. text_uncond / img_uncond are the contexts without the
// text / without the images (null: not used). Returns the final latent tokens.
Mat generate_image(const Bagel& m, KvCache& cond, KvCache* text_uncond, KvCache* img_uncond, const Mat& init_noise,
                   int gh, int gw, int num_timesteps, float shift, const CfgOptions& cfg = {},
                   ImageTrace* trace = nullptr);

}  // namespace insightmap::model
