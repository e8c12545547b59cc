#include "insightmap/model/adamw.hpp"

#include "sgemm.hpp"
#include "vecmath_kernel.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace insightmap::model {

AdamW::AdamW(const ParamStore& ps, const AdamWConfig& cfg) : cfg_(cfg) {
  if (!ps.finalized()) throw std::logic_error("AdamW: the parameter store is not finalized");
  if (!(cfg.lr >= 0) || !(cfg.beta1 >= 0 && cfg.beta1 < 1) || !(cfg.beta2 >= 0 && cfg.beta2 < 1) || !(cfg.eps >= 0))
    throw std::invalid_argument("AdamW: invalid hyper-parameters (lr " + std::to_string(cfg.lr) + ", betas " +
                                std::to_string(cfg.beta1) + "/" + std::to_string(cfg.beta2) + ", eps " +
                                std::to_string(cfg.eps) + ")");
  m_.assign(ps.total_floats(), 0.f);
  v_.assign(ps.total_floats(), 0.f);
}

void AdamW::set_state(int t, std::vector<float> m, std::vector<float> v) {
  if (m.size() != m_.size() || v.size() != v_.size())
    throw std::runtime_error("optimiser state has " + std::to_string(m.size()) + " / " + std::to_string(v.size()) +
                             " floats; the model has " + std::to_string(m_.size()));
  if (t < 0) throw std::runtime_error("optimiser step count " + std::to_string(t) + " is negative");
  t_ = t;
  m_ = std::move(m);
  v_ = std::move(v);
}

void AdamW::step(ParamStore& ps) {
  if (ps.total_floats() != m_.size()) throw std::logic_error("AdamW: parameter store changed size");
  ++t_;
  const float b1 = cfg_.beta1, b2 = cfg_.beta2;
  const float bc1 = 1.f - std::pow(b1, static_cast<float>(t_));
  const float bc2 = 1.f - std::pow(b2, static_cast<float>(t_));
  const float step = cfg_.lr / bc1;
  const float bc2_sqrt = std::sqrt(bc2);
  // The update is element-wise: run it over cache-sized chunks of every trainable tensor, spread
  // over the OpenMP threads; the result is the same float for float whatever the chunking or
  // thread count (on a given path: AVX-512 or portable).
  constexpr Eigen::Index kChunk = 16384;
  struct Chunk {
    int id;
    Eigen::Index begin, n;
  };
  std::vector<Chunk> chunks;
  for (int id = 0; id < ps.size(); ++id) {
    if (!ps.info(id).trainable) continue;
    const Eigen::Index size = static_cast<Eigen::Index>(ps.info(id).size);
    for (Eigen::Index b = 0; b < size; b += kChunk) chunks.push_back({id, b, std::min(kChunk, size - b)});
  }
  const ParamStore& cps = ps;
  float* values = ps.values().data();  // the values arena (marks the values changed, once)
#pragma omp parallel for schedule(dynamic, 8) if (chunks.size() > 64)
  for (size_t c = 0; c < chunks.size(); ++c) {
    const Chunk& ch = chunks[c];
    const auto& inf = cps.info(ch.id);
    const bool decay = cfg_.weight_decay > 0.f && (cfg_.decay_1d || inf.shape.size() > 1);
    const size_t off = inf.offset + static_cast<size_t>(ch.begin);
    float *pp = values + off, *mp = m_.data() + off, *vp = v_.data() + off;
    const float* gp = cps.grad(ch.id) + ch.begin;
    const float keep = decay ? 1.f - cfg_.lr * cfg_.weight_decay : 1.f;
    if (kernels::use_avx512()) {
      kernels::adamw_avx512(pp, mp, vp, gp, ch.n, b1, b2, step, bc2_sqrt, cfg_.eps, keep);
      continue;
    }
    // Eigen array expressions: one vectorised pass per line (sqrt included), each over one
    // cache-sized chunk
    Eigen::Map<Eigen::ArrayXf> p(pp, ch.n), m(mp, ch.n), v(vp, ch.n);
    Eigen::Map<const Eigen::ArrayXf> g(gp, ch.n);
    m = b1 * m + (1.f - b1) * g;
    v = b2 * v + (1.f - b2) * g.square();
    p = p * keep - step * m / (v.sqrt() / bc2_sqrt + cfg_.eps);
  }
}

double clip_grad_norm(ParamStore& ps, double max_norm) {
  double sq = 0;
  for (int id = 0; id < ps.size(); ++id) {
    if (!ps.info(id).trainable) continue;
    const float* g = ps.grad(id);
    for (size_t i = 0; i < ps.info(id).size; ++i) sq += static_cast<double>(g[i]) * g[i];
  }
  const double norm = std::sqrt(sq);
  if (max_norm > 0 && norm > max_norm) {
    const float s = static_cast<float>(max_norm / (norm + 1e-6));
    for (int id = 0; id < ps.size(); ++id) {
      if (!ps.info(id).trainable) continue;
      float* g = ps.grad(id);
      for (size_t i = 0; i < ps.info(id).size; ++i) g[i] *= s;
    }
  }
  return norm;
}

}  // namespace insightmap::model
