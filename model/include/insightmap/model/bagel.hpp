// The Bagel model: shared embeddings, ViT tokens (VitEncoder), latent tokens
// vae2llm(x_t) + temb(t) + latent_pos_embed[pos], the MoT decoder, lm_head and llm2vae; the training
// forward with BAGEL's losses and its full hand-written backward (README 5, 6.1).
//
// Checkpoint directory: config.json (BAGEL field names), model.safetensors (BAGEL tensor names),
// ae.safetensors (the VAE, owned by the vision module) and tokenizer.json. Bagel::load reads
// config.json + model.safetensors; save writes both atomically (each file whole or not at all) and
// copies ae.safetensors / tokenizer.json from `source_dir` when given.
#pragma once

#include "insightmap/model/config.hpp"
#include "insightmap/model/decoder.hpp"
#include "insightmap/model/losses.hpp"
#include "insightmap/model/packed.hpp"
#include "insightmap/model/param_store.hpp"
#include "insightmap/model/timestep.hpp"
#include "insightmap/model/vit.hpp"

#include <cstdint>
#include <string>
#include <vector>

namespace insightmap::model {

// Everything the training forward saves for the backward, plus its outputs.
struct TrainState {
  // permutation: sorted row i (und first, then gen) holds sequence index perm[i]; inv[seq] = row
  std::vector<int> perm, inv;
  int n_und = 0;
  BoolMat mask_sorted;
  DecoderActivations dec;
  VitActivations vit;
  TimestepActivations temb;
  Mat latent_xt;       // (N_lat, p*p*Z) x_t fed to vae2llm
  Mat h_sorted;        // (L, H) final-norm hidden, sorted order
  Mat ce_hidden;       // (N_ce, H)
  Mat ce_probs;        // (N_ce, V)
  std::vector<int> mse_rows;  // latent row k_j of each MSE token
  Mat mse_hidden;      // (N_mse, H)
  const PackedBatch* batch = nullptr;
  LossConfig loss_cfg;
  LossOutputs out;
};

class Bagel {
 public:
  // Declares every parameter of `cfg` (BAGEL names) and fills the frozen sin-cos tables; the other
  // weights are zero until init_random() or load_weights().
  explicit Bagel(const BagelConfig& cfg);

  // N(0, std) Linear/Embedding weights and biases, RMSNorm/LayerNorm weights 1 + N(0, norm_std):
  // a random model for tests and benchmarks (deterministic in seed). Frozen tables untouched.
  void init_random(uint64_t seed, float std = 0.02f, float norm_std = 0.1f);
  // Loads every parameter from a BAGEL state_dict file (strict: names and shapes must match).
  void load_weights(const std::string& model_safetensors);
  // dir/config.json + dir/model.safetensors. A directory with trainer_state.json is first checked
  // against its manifest (manifest.hpp); throws std::runtime_error naming the bad file.
  static Bagel load(const std::string& dir);
  void save(const std::string& dir, const std::string& source_dir = "") const;

  // Training forward over a packed batch (validated first). Fills st (activations and
  // st.out with per-token ce/mse, the reductions and total) and returns st.out.total.
  float forward_train(const PackedBatch& batch, TrainState& st, const LossConfig& lc = {});
  // d total / d parameter, accumulated (+=) into params' gradients for every trainable parameter.
  void backward_train(TrainState& st);

  // LLM input rows (N_lat, H) of latent tokens: vae2llm(x) + temb(t) + latent_pos_embed[pos].
  Mat latent_inputs(const Mat& x, const std::vector<float>& t, const std::vector<int>& pos_ids,
                    TimestepActivations* act = nullptr) const;
  // ViT tokens entering the LLM for one or several images (N, H).
  Mat vit_inputs(const Mat& patches, const std::vector<int>& pos_ids, const std::vector<int>& seqlens) const;
  RowVec embed(int token) const;

  // Which weights decoding reads (DecodeWeights, decoder.hpp): the decoder's und branch and lm_head.
  // f32 (the default) is what the parity tests check.
  void set_decode_weights(DecodeWeights w) { decoder.set_decode_weights(w, {lm_head}); }

  BagelConfig cfg;
  ParamStore params;
  MotDecoder decoder;
  VitEncoder vit;
  TimestepEmbedder time_embedder;
  ParamId embed_tokens = -1, lm_head = -1, vae2llm_w = -1, vae2llm_b = -1, llm2vae_w = -1, llm2vae_b = -1,
          latent_pos = -1;
};

}  // namespace insightmap::model
