// Finite-difference checks of every decoder op's backward (llama.cpp test-backend-ops 'grad' style).
// Each op's scalar test loss is L = sum(y * R) with a fixed random R, so dL/dy = R. Central
// differences in float32 with step h: the truncation error is O(h^2 * f''') and the rounding error
// about eps_f32 * |L| / h. With h = 1e-2, |L| ~ 10 and O(1) curvature both are ~1e-4, so analytic
// and numeric gradients must agree to 1e-3 relative to the largest gradient entry plus 2e-4 abs.
#include "insightmap/model/ops.hpp"
#include "test_llm_util.hpp"

#include <gtest/gtest.h>

#include <functional>

using namespace insightmap::model;
using insightmap::model::testing::randn;

namespace {

constexpr float kH = 1e-2f;
constexpr double kRel = 1e-3, kAbs = 2e-4;

double dot(const Mat& a, const Mat& b) { return static_cast<double>((a.array() * b.array()).sum()); }

// Compares `analytic` with central differences of loss() w.r.t. every entry of x.
void expect_grad(Mat& x, const Mat& analytic, const std::function<double()>& loss, const char* what) {
  ASSERT_EQ(x.size(), analytic.size()) << what;
  const double scale = analytic.cwiseAbs().maxCoeff();
  ASSERT_GT(scale, 1e-4) << what << ": gradient vanishes, the test would prove nothing";
  double worst = 0;
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    const float x0 = x.data()[i];
    x.data()[i] = x0 + kH;
    const double lp = loss();
    x.data()[i] = x0 - kH;
    const double lm = loss();
    x.data()[i] = x0;
    const double fd = (lp - lm) / (2 * kH);
    const double err = std::abs(fd - analytic.data()[i]);
    worst = std::max(worst, err);
    ASSERT_LE(err, kAbs + kRel * scale) << what << " entry " << i << ": analytic " << analytic.data()[i] << " fd "
                                        << fd;
  }
  SUCCEED() << what << " worst " << worst;
}

}  // namespace

TEST(LlmOps, LinearGradients) {
  std::mt19937_64 rng(1);
  Mat x = randn(5, 7, rng), W = randn(4, 7, rng), b = randn(1, 4, rng), R = randn(5, 4, rng);
  auto loss = [&] {
    Mat y(5, 4);
    ops::linear_forward(y, x, W, b.data());
    return dot(y, R);
  };
  Mat dx = Mat::Zero(5, 7), dW = Mat::Zero(4, 7), db = Mat::Zero(1, 4);
  ops::linear_backward_weights(dW, db.data(), R, x);
  ops::linear_backward_input(dx, R, W);
  expect_grad(x, dx, loss, "linear dx");
  expect_grad(W, dW, loss, "linear dW");
  expect_grad(b, db, loss, "linear db");
}

TEST(LlmOps, RmsNormGradients) {
  std::mt19937_64 rng(2);
  Mat x = randn(6, 8, rng), w = randn(1, 8, rng), R = randn(6, 8, rng);
  std::vector<float> rstd(6);
  auto loss = [&] {
    Mat y(6, 8);
    ops::rmsnorm_forward(y, rstd.data(), x, w.data(), 1e-6f);
    return dot(y, R);
  };
  loss();
  Mat dx = Mat::Zero(6, 8), dw = Mat::Zero(1, 8);
  ops::rmsnorm_backward(dx, dw.data(), R, x, w.data(), rstd.data());
  expect_grad(x, dx, loss, "rmsnorm dx");
  expect_grad(w, dw, loss, "rmsnorm dw");
}

TEST(LlmOps, RopeIsARotationAndItsBackwardIsTheTranspose) {
  std::mt19937_64 rng(3);
  const int heads = 3, hd = 8;
  Mat x = randn(4, heads * hd, rng), R = randn(4, heads * hd, rng);
  const auto t = ops::rope_table({0, 5, 17, 300}, hd, 10000.f);
  Mat y = x;
  ops::rope_forward(y, t, heads, hd);
  // position 0 is the identity; norms are preserved per head
  EXPECT_LE((y.row(0) - x.row(0)).cwiseAbs().maxCoeff(), 0.f);
  for (int r = 0; r < 4; ++r)
    for (int h = 0; h < heads; ++h)
      EXPECT_NEAR(y.row(r).segment(h * hd, hd).norm(), x.row(r).segment(h * hd, hd).norm(), 1e-5);
  // non-interleaved halves: element i pairs with i + hd/2
  const float c = t.cos(1, 0), s = t.sin(1, 0);
  EXPECT_NEAR(y(1, 0), x(1, 0) * c - x(1, hd / 2) * s, 1e-6);
  EXPECT_NEAR(y(1, hd / 2), x(1, hd / 2) * c + x(1, 0) * s, 1e-6);
  auto loss = [&] {
    Mat z = x;
    ops::rope_forward(z, t, heads, hd);
    return dot(z, R);
  };
  Mat dx = R;
  ops::rope_backward(dx, t, heads, hd);
  expect_grad(x, dx, loss, "rope dx");
}

TEST(LlmOps, SwigluGradients) {
  std::mt19937_64 rng(4);
  Mat g = randn(5, 6, rng), u = randn(5, 6, rng), R = randn(5, 6, rng);
  auto loss = [&] {
    Mat h(5, 6);
    ops::swiglu_forward(h, g, u);
    return dot(h, R);
  };
  Mat dg(5, 6), du(5, 6);
  ops::swiglu_backward(dg, du, R, g, u);
  expect_grad(g, dg, loss, "swiglu dg");
  expect_grad(u, du, loss, "swiglu du");
}

TEST(LlmOps, GqaAttentionGradientsUnderAnArbitraryMask) {
  std::mt19937_64 rng(5);
  const ops::AttnShape s{4, 2, 4};  // G = 2: heads 0,1 -> kv head 0; heads 2,3 -> kv head 1
  const int Tq = 6, Tk = 7;
  Mat q = randn(Tq, 16, rng), k = randn(Tk, 8, rng), v = randn(Tk, 8, rng), R = randn(Tq, 16, rng);
  BoolMat mask(Tq, Tk);
  std::bernoulli_distribution keep(0.6);
  for (int r = 0; r < Tq; ++r) {
    for (int c = 0; c < Tk; ++c) mask(r, c) = keep(rng);
    mask(r, r) = 1;
  }
  std::vector<float> P(static_cast<size_t>(4 * Tq * Tk));
  auto loss = [&] {
    Mat o(Tq, 16);
    ops::attention_forward(o, P.data(), q, k, v, mask, s);
    return dot(o, R);
  };
  loss();
  // masked keys get exactly zero probability
  for (int h = 0; h < 4; ++h)
    for (int r = 0; r < Tq; ++r)
      for (int c = 0; c < Tk; ++c)
        if (!mask(r, c)) {
          EXPECT_EQ(P[static_cast<size_t>((h * Tq + r) * Tk + c)], 0.f);
        }
  Mat dq(Tq, 16), dk(Tk, 8), dv(Tk, 8);
  ops::attention_backward(dq, dk, dv, R, P.data(), q, k, v, mask, s);
  expect_grad(q, dq, loss, "attention dq");
  expect_grad(k, dk, loss, "attention dk");
  expect_grad(v, dv, loss, "attention dv");
}

// The attention skips keys outside each block of query rows' span. Against a dense double-precision
// reference on a packed sequence of two samples (causal text, then a sample whose image sees its
// own text and itself): spans start late (the second sample) and end early (causal rows).
TEST(LlmOps, AttentionOverKeySpansMatchesADenseReference) {
  std::mt19937_64 rng(15);
  const ops::AttnShape s{4, 2, 8};
  const int T = 150, QD = 32, KD = 16, hd = 8, G = 2;
  Mat q = randn(T, QD, rng), k = randn(T, KD, rng), v = randn(T, KD, rng), R = randn(T, QD, rng);
  BoolMat mask = BoolMat::Zero(T, T);
  for (int r = 0; r < 70; ++r)
    for (int c = 0; c <= r; ++c) mask(r, c) = 1;  // sample 1: causal text
  for (int r = 70; r < T; ++r)
    for (int c = 70; c < T; ++c) mask(r, c) = r < 110 ? c <= r : c < T;  // sample 2: text, then a full image
  std::vector<float> P(static_cast<size_t>(4 * T * T));
  Mat o(T, QD), dq(T, QD), dk(T, KD), dv(T, KD);
  ops::attention_forward(o, P.data(), q, k, v, mask, s);
  ops::attention_backward(dq, dk, dv, R, P.data(), q, k, v, mask, s);
  using MatD = Eigen::MatrixXd;
  MatD ro = MatD::Zero(T, QD), rdq = MatD::Zero(T, QD), rdk = MatD::Zero(T, KD), rdv = MatD::Zero(T, KD);
  for (int j = 0; j < 4; ++j) {
    const int g = j / G;
    const MatD qj = q.middleCols(j * hd, hd).cast<double>(), kg = k.middleCols(g * hd, hd).cast<double>(),
               vg = v.middleCols(g * hd, hd).cast<double>(), dO = R.middleCols(j * hd, hd).cast<double>();
    MatD S = qj * kg.transpose() / std::sqrt(double(hd));
    for (int r = 0; r < T; ++r) {
      double mx = -1e300;
      for (int c = 0; c < T; ++c)
        if (mask(r, c)) mx = std::max(mx, S(r, c));
      double sum = 0;
      for (int c = 0; c < T; ++c) sum += S(r, c) = mask(r, c) ? std::exp(S(r, c) - mx) : 0.0;
      S.row(r) /= sum;
    }
    for (int r = 0; r < T; ++r)
      for (int c = 0; c < T; ++c) ASSERT_NEAR(P[static_cast<size_t>((j * T + r) * T + c)], S(r, c), 1e-5);
    ro.middleCols(j * hd, hd) = S * vg;
    const MatD dP = dO * vg.transpose();
    const Eigen::VectorXd rs = (S.array() * dP.array()).rowwise().sum();
    const MatD dS = (S.array() * (dP.array().colwise() - rs.array())).matrix() / std::sqrt(double(hd));
    rdq.middleCols(j * hd, hd) = dS * kg;
    rdk.middleCols(g * hd, hd) += dS.transpose() * qj;
    rdv.middleCols(g * hd, hd) += S.transpose() * dO;
  }
  EXPECT_LE((o.cast<double>() - ro).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_LE((dq.cast<double>() - rdq).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_LE((dk.cast<double>() - rdk).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_LE((dv.cast<double>() - rdv).cwiseAbs().maxCoeff(), 1e-4);
}

TEST(LlmOps, GqaHeadMappingIsJDivG) {
  // With v = one-hot of the KV head, head j's output reveals which KV head it read.
  const ops::AttnShape s{4, 2, 2};
  Mat q = Mat::Zero(1, 8), k = Mat::Zero(1, 4), v(1, 4);
  v << 1, 1, 2, 2;  // kv head 0 values = 1, kv head 1 values = 2
  Mat o(1, 8);
  ops::attention_forward(o, nullptr, q, k, v, BoolMat::Ones(1, 1), s);
  EXPECT_FLOAT_EQ(o(0, 0), 1.f);  // head 0 -> kv 0
  EXPECT_FLOAT_EQ(o(0, 2), 1.f);  // head 1 -> kv 0
  EXPECT_FLOAT_EQ(o(0, 4), 2.f);  // head 2 -> kv 1
  EXPECT_FLOAT_EQ(o(0, 6), 2.f);  // head 3 -> kv 1
}

TEST(LlmOps, AttentionRejectsAQueryWithNoVisibleKey) {
  Mat q = Mat::Zero(2, 4), k = Mat::Zero(2, 4), v = Mat::Zero(2, 4), o(2, 4);
  BoolMat m = BoolMat::Ones(2, 2);
  m.row(1).setZero();
  EXPECT_THROW(ops::attention_forward(o, nullptr, q, k, v, m, {1, 1, 4}), std::invalid_argument);
}

TEST(LlmOps, CrossEntropyAndMseGradients) {
  std::mt19937_64 rng(6);
  Mat logits = randn(4, 9, rng);
  const std::vector<int> labels = {0, 8, 3, 3};
  const std::vector<float> coef = {0.25f, 0.5f, 1.f, 0.1f};
  Mat probs;
  auto ce_loss = [&] {
    const auto ce = ops::cross_entropy_forward(probs, logits, labels);
    double l = 0;
    for (size_t i = 0; i < ce.size(); ++i) l += coef[i] * ce[i];
    return l;
  };
  // a uniform row has ce = ln V
  Mat flat = Mat::Zero(1, 9);
  Mat pf;
  EXPECT_NEAR(ops::cross_entropy_forward(pf, flat, {2})[0], std::log(9.0), 1e-6);
  ce_loss();
  Mat dl(4, 9);
  ops::cross_entropy_backward(dl, probs, labels, coef);
  expect_grad(logits, dl, ce_loss, "cross entropy dlogits");
  EXPECT_THROW(ops::cross_entropy_forward(pf, flat, {9}), std::invalid_argument);

  Mat pred = randn(3, 5, rng), target = randn(3, 5, rng);
  const std::vector<float> mc = {1.f, 0.5f, 2.f};
  auto mse_loss = [&] {
    const auto m = ops::mse_forward(pred, target);
    return mc[0] * m[0] + mc[1] * m[1] + mc[2] * m[2];
  };
  Mat dp(3, 5);
  ops::mse_backward(dp, pred, target, mc);
  expect_grad(pred, dp, mse_loss, "mse dpred");
}

#include "insightmap/model/losses.hpp"

TEST(LlmLosses, FlowTimestepSamplingAndInterpolation) {
  std::mt19937_64 rng(3);
  double mean1 = 0, mean3 = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const float t1 = sample_flow_timestep(rng, 1.f);
    ASSERT_GT(t1, 0.f);
    ASSERT_LT(t1, 1.f);
    mean1 += t1;
    mean3 += sample_flow_timestep(rng, 3.f);
  }
  mean1 /= n;
  mean3 /= n;
  EXPECT_NEAR(mean1, 0.5, 0.01);  // sigmoid(N(0,1)) is symmetric about 1/2
  EXPECT_GT(mean3, 0.65);         // a shift > 1 moves t towards 1 (noisier)
  EXPECT_FLOAT_EQ(shift_timestep(0.5f, 3.f), 0.75f);
  EXPECT_FLOAT_EQ(shift_timestep(0.3f, 1.f), 0.3f);
  Mat x0(2, 2), nz(2, 2);
  x0 << 1, 2, 3, 4;
  nz << -1, 0, 1, 0;
  const Mat xt = flow_interpolate(x0, nz, {0.f, 0.25f});
  EXPECT_EQ(Mat(xt.row(0)), Mat(x0.row(0)));
  EXPECT_FLOAT_EQ(xt(1, 0), 0.75f * 3 + 0.25f * 1);
}
