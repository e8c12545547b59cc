#include "insightmap/model/ops.hpp"

#include "sgemm.hpp"
#include "vecmath_kernel.hpp"
#include "vision_gemm.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace insightmap::model::ops {

const char* gemm_path() { return kernels::sgemm_path(); }

// ---- linear ---------------------------------------------------------------------------------------

void linear_forward(MatRef y, const CMatRef& x, const CMatRef& W, const float* b) {
  vision::detail::gemm(y, x, W.transpose(), /*accumulate=*/false);
  if (b) y.rowwise() += Eigen::Map<const RowVec>(b, W.rows());
}

// Outside a parallel region each product is split over the model's threads by output slices, each
// slice a serial product over the full inner dimension (detail::gemm); inside one it stays serial.
void linear_backward_weights(MatRef dW, float* db, const CMatRef& dy, const CMatRef& x) {
  if (dy.rows() == 0) return;
  vision::detail::gemm(dW, dy.transpose(), x, /*accumulate=*/true);
  if (db) Eigen::Map<RowVec>(db, dy.cols()) += dy.colwise().sum();
}

void linear_backward_input(MatRef dx, const CMatRef& dy, const CMatRef& W) {
  if (dy.rows() == 0) return;
  vision::detail::gemm(dx, dy, W, /*accumulate=*/true);
}

// ---- RMSNorm --------------------------------------------------------------------------------------

void rmsnorm_forward(MatRef y, float* rstd, const CMatRef& x, const float* w, float eps) {
  const Eigen::Index C = x.cols();
  Eigen::Map<const RowVec> wv(w, C);
  for (Eigen::Index t = 0; t < x.rows(); ++t) {
    const float ms = x.row(t).squaredNorm() / static_cast<float>(C);
    const float r = 1.f / std::sqrt(ms + eps);
    rstd[t] = r;
    y.row(t) = (x.row(t) * r).cwiseProduct(wv);
  }
}

void rmsnorm_backward(MatRef dx, float* dw, const CMatRef& dy, const CMatRef& x, const float* w, const float* rstd) {
  const Eigen::Index C = x.cols();
  Eigen::Map<const RowVec> wv(w, C);
  Eigen::Map<RowVec> dwv(dw, C);
  // y = w * xhat, xhat = x r;  dxhat = w*dy;  dx = r (dxhat - xhat * mean(dxhat * xhat)).
  for (Eigen::Index t = 0; t < x.rows(); ++t) {
    const float r = rstd[t];
    const RowVec xhat = x.row(t) * r;
    dwv += dy.row(t).cwiseProduct(xhat);
    const RowVec dxhat = dy.row(t).cwiseProduct(wv);
    const float m = dxhat.dot(xhat) / static_cast<float>(C);
    dx.row(t) += r * (dxhat - xhat * m);
  }
}

// ---- RoPE -----------------------------------------------------------------------------------------

RopeTable rope_table(const std::vector<int>& positions, int head_dim, float theta) {
  const int half = head_dim / 2;
  std::vector<float> inv_freq(half);
  for (int i = 0; i < half; ++i) {
    // float32 exactly as torch: theta ** (arange(0, d, 2).float() / d), then 1.0 / that.
    const float e = static_cast<float>(2 * i) / static_cast<float>(head_dim);
    inv_freq[i] = 1.f / std::pow(theta, e);
  }
  RopeTable t;
  t.cos.resize(static_cast<Eigen::Index>(positions.size()), half);
  t.sin.resize(static_cast<Eigen::Index>(positions.size()), half);
  for (size_t r = 0; r < positions.size(); ++r) {
    const float p = static_cast<float>(positions[r]);
    for (int i = 0; i < half; ++i) {
      const float a = p * inv_freq[i];
      t.cos(static_cast<Eigen::Index>(r), i) = std::cos(a);
      t.sin(static_cast<Eigen::Index>(r), i) = std::sin(a);
    }
  }
  return t;
}

namespace {
template <bool Inverse>
void rope_apply(MatRef x, const RopeTable& t, int heads, int head_dim, Eigen::Index row0) {
  if (row0 < 0 || t.cos.rows() < row0 + x.rows())
    throw std::invalid_argument("rope: table has " + std::to_string(t.cos.rows()) + " rows, x needs rows " +
                                std::to_string(row0) + ".." + std::to_string(row0 + x.rows() - 1));
  const int half = head_dim / 2;
  for (Eigen::Index r = 0; r < x.rows(); ++r) {
    const float* c = &t.cos(row0 + r, 0);
    const float* s = &t.sin(row0 + r, 0);
    float* row = &x(r, 0);
    for (int h = 0; h < heads; ++h) {
      float* a = row + h * head_dim;
      float* b = a + half;
      for (int i = 0; i < half; ++i) {
        const float x1 = a[i], x2 = b[i];
        if constexpr (!Inverse) {
          a[i] = x1 * c[i] - x2 * s[i];
          b[i] = x2 * c[i] + x1 * s[i];
        } else {
          a[i] = x1 * c[i] + x2 * s[i];
          b[i] = x2 * c[i] - x1 * s[i];
        }
      }
    }
  }
}
}  // namespace

void rope_forward(MatRef x, const RopeTable& t, int heads, int head_dim, Eigen::Index row0) {
  rope_apply<false>(x, t, heads, head_dim, row0);
}
void rope_backward(MatRef dx, const RopeTable& t, int heads, int head_dim, Eigen::Index row0) {
  rope_apply<true>(dx, t, heads, head_dim, row0);
}

// ---- SwiGLU ---------------------------------------------------------------------------------------

void swiglu_forward(MatRef h, const CMatRef& g, const CMatRef& u) {
  if (kernels::use_avx512()) {
    for (Eigen::Index r = 0; r < h.rows(); ++r)
      kernels::silu_mul_avx512(h.row(r).data(), g.row(r).data(), u.row(r).data(), h.cols());
    return;
  }
  h = (g.array() / (1.f + (-g.array()).exp())) * u.array();
}

void swiglu_backward(MatRef dg, MatRef du, const CMatRef& dh, const CMatRef& g, const CMatRef& u) {
  if (kernels::use_avx512()) {
    for (Eigen::Index r = 0; r < dh.rows(); ++r)
      kernels::silu_mul_backward_avx512(dg.row(r).data(), du.row(r).data(), dh.row(r).data(), g.row(r).data(),
                                        u.row(r).data(), dh.cols());
    return;
  }
  const auto s = (1.f / (1.f + (-g.array()).exp())).eval();  // sigmoid(g)
  du = dh.array() * g.array() * s;
  // d silu(g)/dg = s (1 + g (1 - s))
  dg = dh.array() * u.array() * s * (1.f + g.array() * (1.f - s));
}

// ---- attention ------------------------------------------------------------------------------------

namespace {

// Query rows [r0, r1) allow keys only inside [lo, hi): a block's products and softmax skip the keys
// outside (later text of a causal split, other samples of a packed sequence). Blocks of kSpanRows
// rows: small enough to follow a causal mask closely, large enough for whole kernel tiles.
struct KeySpan {
  Eigen::Index r0, r1, lo, hi;
};
constexpr Eigen::Index kSpanRows = 48;

std::vector<KeySpan> key_spans(const BoolMat& allowed) {
  const Eigen::Index Tq = allowed.rows(), Tk = allowed.cols();
  std::vector<KeySpan> out;
  for (Eigen::Index r0 = 0; r0 < Tq; r0 += kSpanRows) {
    KeySpan sp{r0, std::min(Tq, r0 + kSpanRows), Tk, 0};
    for (Eigen::Index r = sp.r0; r < sp.r1; ++r) {
      const uint8_t* m = allowed.row(r).data();
      Eigen::Index a = 0, b = Tk;
      while (a < Tk && !m[a]) ++a;
      if (a == Tk) throw std::invalid_argument("attention: query " + std::to_string(r) + " may attend to no key");
      while (!m[b - 1]) --b;
      sp.lo = std::min(sp.lo, a);
      sp.hi = std::max(sp.hi, b);
    }
    out.push_back(sp);
  }
  return out;
}

void check_mask(const BoolMat& allowed, Eigen::Index Tq, Eigen::Index Tk) {
  if (allowed.rows() != Tq || allowed.cols() != Tk)
    throw std::invalid_argument("attention: mask is " + std::to_string(allowed.rows()) + "x" +
                                std::to_string(allowed.cols()) + ", expected " + std::to_string(Tq) + "x" +
                                std::to_string(Tk));
}

}  // namespace

void attention_forward(MatRef o, float* P, const CMatRef& q, const CMatRef& k, const CMatRef& v, const BoolMat& allowed,
                       const AttnShape& s) {
  const Eigen::Index Tq = q.rows(), Tk = k.rows();
  check_mask(allowed, Tq, Tk);
  const std::vector<KeySpan> spans = key_spans(allowed);
  const bool fast = kernels::use_avx512();
  const int G = s.heads / s.kv_heads, hd = s.head_dim;
  const float scale = 1.f / std::sqrt(static_cast<float>(hd));
  std::vector<float> scratch;
  if (!P) scratch.resize(static_cast<size_t>(s.heads) * Tq * Tk);
  float* probs = P ? P : scratch.data();
  // threads pay off from a few tens of thousands of multiply-adds (one decoded token over a few
  // hundred cached keys); tinier problems stay on the calling thread
  const bool par = static_cast<double>(Tq) * Tk * hd * s.heads > 4e4;
#pragma omp parallel for schedule(static) if (par)
  for (int j = 0; j < s.heads; ++j) {
    const int g = j / G;
    Eigen::Map<Mat> S(probs + static_cast<size_t>(j) * Tq * Tk, Tq, Tk);
    for (const KeySpan& sp : spans) {
      const Eigen::Index n = sp.r1 - sp.r0, w = sp.hi - sp.lo;
      auto Sb = S.block(sp.r0, sp.lo, n, w);
      // probabilities outside the span are exactly 0 (the backward reads whole rows of P)
      S.middleRows(sp.r0, n).leftCols(sp.lo).setZero();
      S.middleRows(sp.r0, n).rightCols(Tk - sp.hi).setZero();
      vision::detail::gemm(Sb, q.block(sp.r0, j * hd, n, hd), k.block(sp.lo, g * hd, w, hd).transpose(), false);
      // masked softmax over keys of scale * S: masked entries are exactly 0
      if (fast) {
        for (Eigen::Index r = 0; r < n; ++r)
          kernels::softmax_masked_avx512(&Sb(r, 0), allowed.row(sp.r0 + r).data() + sp.lo, w, scale);
      } else {
        // the max is taken over allowed keys, the exp of masked entries is multiplied by 0
        const auto keep = allowed.block(sp.r0, sp.lo, n, w).cast<float>().array();
        const float ninf = -std::numeric_limits<float>::infinity();
        Mat z = (keep > 0.5f).select(Sb.array() * scale, ninf).matrix();
        const Eigen::VectorXf mx = z.rowwise().maxCoeff();
        z = ((z.colwise() - mx).array().exp() * keep).matrix();
        const Eigen::VectorXf inv = z.rowwise().sum().cwiseInverse();  // sum >= 1 (the max gives exp(0))
        Sb = inv.asDiagonal() * z;
      }
      vision::detail::gemm(o.block(sp.r0, j * hd, n, hd), Sb, v.block(sp.lo, g * hd, w, hd), false);
    }
  }
}

void attention_backward(MatRef dq, MatRef dk, MatRef dv, const CMatRef& dout, const float* P, const CMatRef& q,
                        const CMatRef& k, const CMatRef& v, const BoolMat& allowed, const AttnShape& s) {
  const Eigen::Index Tq = q.rows(), Tk = k.rows();
  check_mask(allowed, Tq, Tk);
  const std::vector<KeySpan> spans = key_spans(allowed);
  const int G = s.heads / s.kv_heads;
  const int hd = s.head_dim;
  const float scale = 1.f / std::sqrt(static_cast<float>(hd));
  // Per query head partial dK/dV, summed per KV group afterwards (no two threads write one buffer).
  std::vector<Mat> dk_part(s.heads), dv_part(s.heads);
  const bool par = static_cast<double>(Tq) * Tk * hd * s.heads > 2e5;
#pragma omp parallel for schedule(static) if (par)
  for (int j = 0; j < s.heads; ++j) {
    const int g = j / G;
    Eigen::Map<const Mat> Pj(P + static_cast<size_t>(j) * Tq * Tk, Tq, Tk);
    dk_part[j].setZero(Tk, hd);
    dv_part[j].setZero(Tk, hd);
    Mat dS;
    for (const KeySpan& sp : spans) {
      const Eigen::Index n = sp.r1 - sp.r0, w = sp.hi - sp.lo;
      const auto Pb = Pj.block(sp.r0, sp.lo, n, w);
      const auto dOb = dout.block(sp.r0, j * hd, n, hd);
      vision::detail::gemm(dv_part[j].middleRows(sp.lo, w), Pb.transpose(), dOb, true);
      dS.resize(n, w);  // dP
      vision::detail::gemm(dS, dOb, v.block(sp.lo, g * hd, w, hd).transpose(), false);
      // softmax backward: dS = scale * P * (dP - rowsum(P * dP))
      if (kernels::use_avx512()) {
        for (Eigen::Index r = 0; r < n; ++r)
          kernels::softmax_backward_avx512(&dS(r, 0), Pj.data() + (sp.r0 + r) * Tk + sp.lo, w, scale);
      } else {
        const Eigen::VectorXf rs = (Pb.array() * dS.array()).rowwise().sum();
        dS = Pb.array() * (dS.array().colwise() - rs.array());
        dS *= scale;
      }
      vision::detail::gemm(dq.block(sp.r0, j * hd, n, hd), dS, k.block(sp.lo, g * hd, w, hd), false);
      vision::detail::gemm(dk_part[j].middleRows(sp.lo, w), dS.transpose(), q.block(sp.r0, j * hd, n, hd), true);
    }
  }
  dk.setZero();
  dv.setZero();
  for (int j = 0; j < s.heads; ++j) {
    const int g = j / G;
    dk.middleCols(g * hd, hd) += dk_part[j];
    dv.middleCols(g * hd, hd) += dv_part[j];
  }
}

// ---- losses ---------------------------------------------------------------------------------------

std::vector<float> cross_entropy_forward(Mat& probs, const CMatRef& logits, const std::vector<int>& labels) {
  const Eigen::Index N = logits.rows(), V = logits.cols();
  if (static_cast<Eigen::Index>(labels.size()) != N)
    throw std::invalid_argument("cross_entropy: " + std::to_string(labels.size()) + " labels for " + std::to_string(N) +
                                " rows");
  probs.resize(N, V);
  std::vector<float> ce(static_cast<size_t>(N));
  for (Eigen::Index i = 0; i < N; ++i) {
    const int y = labels[static_cast<size_t>(i)];
    if (y < 0 || y >= V)
      throw std::invalid_argument("cross_entropy: label " + std::to_string(y) + " outside [0, " + std::to_string(V) +
                                  ")");
    if (kernels::use_avx512()) {
      ce[static_cast<size_t>(i)] =
          kernels::softmax_lse_avx512(probs.row(i).data(), logits.row(i).data(), V) - logits(i, y);
      continue;
    }
    const float mx = logits.row(i).maxCoeff();
    probs.row(i) = (logits.row(i).array() - mx).exp();
    const float sum = probs.row(i).sum();
    probs.row(i) /= sum;
    ce[static_cast<size_t>(i)] = std::log(sum) + mx - logits(i, y);
  }
  return ce;
}

void cross_entropy_backward(MatRef dlogits, const CMatRef& probs, const std::vector<int>& labels,
                            const std::vector<float>& coef) {
  for (Eigen::Index i = 0; i < probs.rows(); ++i) {
    const float c = coef[static_cast<size_t>(i)];
    dlogits.row(i) = probs.row(i) * c;
    dlogits(i, labels[static_cast<size_t>(i)]) -= c;
  }
}

std::vector<float> mse_forward(const CMatRef& pred, const CMatRef& target) {
  if (pred.rows() != target.rows() || pred.cols() != target.cols())
    throw std::invalid_argument("mse: prediction and target shapes differ");
  std::vector<float> m(static_cast<size_t>(pred.rows()));
  for (Eigen::Index i = 0; i < pred.rows(); ++i)
    m[static_cast<size_t>(i)] = (pred.row(i) - target.row(i)).squaredNorm() / static_cast<float>(pred.cols());
  return m;
}

void mse_backward(MatRef dpred, const CMatRef& pred, const CMatRef& target, const std::vector<float>& coef) {
  const float inv_c = 2.f / static_cast<float>(pred.cols());
  for (Eigen::Index i = 0; i < pred.rows(); ++i)
    dpred.row(i) = (pred.row(i) - target.row(i)) * (coef[static_cast<size_t>(i)] * inv_c);
}

}  // namespace insightmap::model::ops
