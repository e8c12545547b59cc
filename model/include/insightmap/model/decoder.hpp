// BAGEL's Mixture-of-Transformers decoder (Qwen2 layers with an und and a gen ("_moe_gen") branch of
// every per-token weight; README 5.2). One joint attention over all tokens with GQA; RoPE after the
// q/k RMSNorm; final RMSNorm per branch.
//
// Token order: the decoder works on tokens SORTED BY EXPERT: rows [0, n_und) use the und weights,
// rows [n_und, T) the gen weights, so every per-token layer is two dense GEMMs on contiguous blocks.
// Attention is permutation-equivariant, so the caller permutes the position ids and the mask the
// same way (Bagel does this); the KV cache is kept in the sequence's own order (see forward_cached).
#pragma once

#include "insightmap/model/arena.hpp"
#include "insightmap/model/config.hpp"
#include "insightmap/model/kv_cache.hpp"
#include "insightmap/model/ops.hpp"
#include "insightmap/model/param_store.hpp"

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace insightmap::model {

namespace detail {
class PackedWeights;
}

enum Expert { kUnd = 0, kGen = 1 };

// The weights that decoding (forward_decode_batch: decode_step, decode_step_batch, generate_text)
// reads. f32: the parameters themselves (what the parity tests check). bf16: copies rounded to
// bfloat16 (8 significant bits, relative error <= 2^-8 per weight, accumulated in float32) at half
// the bytes. Decoding a token reads every weight of the und branch and lm_head once and is bound
// by memory bandwidth, so bf16 roughly halves its time; its logits then differ from f32's at that
// precision (the KV rows it writes too). Prefill, flow queries and training always read f32. The
// fast path needs AVX-512 (kernels::use_avx512); elsewhere the copies are read by a portable loop
// that is slower than float32 through OpenBLAS, so keep f32 there.
enum class DecodeWeights { f32, bf16 };
// "f32" / "bf16", and back (throws std::invalid_argument naming the bad value).
const char* decode_weights_name(DecodeWeights w);
DecodeWeights parse_decode_weights(const std::string& s);

struct DecoderLayerParams {
  // [expert]: kUnd = plain BAGEL name, kGen = its _moe_gen twin.
  ParamId in_norm[2], q_w[2], q_b[2], k_w[2], k_b[2], v_w[2], v_b[2], o_w[2], q_norm[2], k_norm[2];
  ParamId post_norm[2], gate[2], up[2], down[2];
};

// Saved activations of one training forward, views into a planned arena (sizes in the table of
// MotDecoder::plan_activations). T = tokens of the bound sequence.
struct DecoderActivations {
  ActivationArena arena;
  struct LayerSlots {
    int x_in, a, rstd1, qp, qr, kp, kr, q, k, v, P, o, x_mid, b, rstd2, g, u, m;
  };
  std::vector<LayerSlots> layer;
  int x_out = -1, rstd_f = -1;
  // backward scratch
  int d_x = -1, d_a = -1, d_q = -1, d_k = -1, d_v = -1, d_qp = -1, d_kp = -1, d_o = -1, d_b = -1, d_g = -1,
      d_u = -1, d_m = -1;
  int T = 0, n_und = 0;
  ops::RopeTable rope;
  const BoolMat* mask = nullptr;  // the forward's mask (must outlive the backward)
};

class MotDecoder {
 public:
  // Registers every language_model.model.layers.*, norm, norm_moe_gen tensor. freeze_und marks the
  // und branch (and the und final norm) frozen.
  void declare(ParamStore& ps, const LlmConfig& cfg);
  const LlmConfig& config() const { return cfg_; }

  // Plans the activation arena for sequences of up to max_tokens tokens (training).
  void plan_activations(DecoderActivations& act, int max_tokens) const;

  // Training / full-sequence forward. x (T, H) sorted by expert (n_und und rows first), positions
  // (T) and allowed (T, T) in the same sorted order. Returns the final-norm hidden states (T, H).
  // Saves activations into `act` (planned for >= T tokens).
  Mat forward(const ParamStore& ps, const Mat& x, int n_und, const std::vector<int>& positions,
              const BoolMat& allowed, DecoderActivations& act) const;
  // dh (T, H): gradient w.r.t. forward's output. Accumulates every trainable parameter gradient and
  // returns d x (T, H) (gradient w.r.t. the decoder input, same sorted order).
  Mat backward(ParamStore& ps, const Mat& dh, DecoderActivations& act) const;

  // Inference over a chunk of n new tokens against a KV cache. x (n, H) sorted by expert (n_und
  // und rows first); chunk_index[i] = position of sorted row i inside the chunk (its cache row is
  // cache.len + chunk_index[i]); positions (n) per sorted row; allowed_new (n, n) in CHUNK order
  // (query chunk index, key chunk index). Every new token sees all committed cache rows. Writes the
  // chunk's K/V to cache rows [len, len+n); with commit the cache grows by n, without (flow
  // queries) those rows stay scratch. Returns the final-norm hidden states (n, H), sorted order.
  Mat forward_cached(const ParamStore& ps, const Mat& x, int n_und, const std::vector<int>& chunk_index,
                     const std::vector<int>& positions, const BoolMat& allowed_new, KvCache& cache,
                     bool commit) const;

  // Batched single-token decoding: token b (row b of x, und expert) is appended to caches[b] at
  // position positions[b] and attends to that cache only. Returns hidden states (B, H). Commits.
  // Reads the weights set_decode_weights chose.
  Mat forward_decode_batch(const ParamStore& ps, const Mat& x, const std::vector<int>& positions,
                           const std::vector<KvCache*>& caches) const;

  // Name of a layer parameter, e.g. param_name(0, "self_attn.q_proj.weight", kGen) ->
  // "language_model.model.layers.0.self_attn.q_proj_moe_gen.weight".
  static std::string param_name(int layer, const std::string& module, const std::string& leaf, Expert e);

  ParamId final_norm[2] = {-1, -1};
  std::vector<DecoderLayerParams> layers;

  // How many times the layers' linear weights were packed for the matrix kernel: once per change of
  // the ParamStore's values (see ParamStore::version), not once per forward.
  int64_t weight_packs() const;

  // Which copy of the layers' linear weights, and of `extra` weights (Bagel's lm_head), decoding
  // reads (see DecodeWeights). Takes effect on the next forward; copies are made on first use.
  void set_decode_weights(DecodeWeights w, std::vector<ParamId> extra = {});
  DecodeWeights decode_weights() const { return bf16_ids_.empty() ? DecodeWeights::f32 : DecodeWeights::bf16; }
  // y = x W^T (+ b) for one of the weights the decoder prepares (its layers' and the extra ones);
  // with `decoding`, from the copy set_decode_weights chose. Any other weight is read as stored.
  void project(MatRef y, const CMatRef& x, const ParamStore& ps, ParamId w, const float* b, bool decoding) const;

 private:
  // The packed W^T of every layer's linear weights (model/src/packed_weights.hpp); a copy of the
  // decoder starts with none of its own.
  class PackSlot {
   public:
    PackSlot();
    PackSlot(const PackSlot&);
    PackSlot& operator=(const PackSlot&);
    ~PackSlot();
    detail::PackedWeights& get() const { return *p_; }

   private:
    std::unique_ptr<detail::PackedWeights> p_;
  };
  const detail::PackedWeights& packed(const ParamStore& ps) const;

  LlmConfig cfg_;
  // prepared_: linear_weights_ + the extra ones; bf16_ids_: those with bfloat16 copies (none: f32)
  std::vector<ParamId> linear_weights_, prepared_, bf16_ids_;
  PackSlot packs_;
};

}  // namespace insightmap::model
