// AdamW (decoupled weight decay, PyTorch's torch.optim.AdamW update) over a ParamStore, with its
// two moment arenas laid out like the store's value arena, and gradient clipping by global norm.
//   m = b1 m + (1-b1) g;  v = b2 v + (1-b2) g^2;  p *= 1 - lr*wd;
//   p -= lr * (m / (1-b1^t)) / (sqrt(v / (1-b2^t)) + eps)
// Frozen parameters (ParamInfo::trainable == false) are skipped: no update, no decay.
#pragma once

#include "insightmap/model/param_store.hpp"

#include <vector>

namespace insightmap::model {

struct AdamWConfig {
  float lr = 1e-4f;
  float beta1 = 0.9f;
  float beta2 = 0.95f;  // BAGEL's training default
  float eps = 1e-15f;   // BAGEL's training default (tiny: the update is ~sign(g) early on)
  float weight_decay = 0.f;
  bool decay_1d = true;  // false: no decay on 1-D parameters (biases, norm weights)
};

class AdamW {
 public:
  AdamW(const ParamStore& ps, const AdamWConfig& cfg);
  // One update from the gradients in `ps` (which are left as they are).
  void step(ParamStore& ps);
  int steps() const { return t_; }
  AdamWConfig& config() { return cfg_; }
  const std::vector<float>& first_moment() const { return m_; }
  const std::vector<float>& second_moment() const { return v_; }
  // Restores a saved state (step count and both moments, e.g. for a resumed training run);
  // throws std::runtime_error when the sizes differ from the store's or t < 0.
  void set_state(int t, std::vector<float> m, std::vector<float> v);

 private:
  AdamWConfig cfg_;
  std::vector<float> m_, v_;  // same offsets as ParamStore::values()
  int t_ = 0;
};

// Global L2 norm of the trainable gradients; when it exceeds max_norm (> 0) every trainable
// gradient is scaled by max_norm / (norm + 1e-6) (torch.nn.utils.clip_grad_norm_). Returns the
// norm before clipping.
double clip_grad_norm(ParamStore& ps, double max_norm);

}  // namespace insightmap::model
