// The matrix-product and element-wise kernels (model/src/sgemm*.{hpp,cpp}, vecmath_*): every
// shape class, stride pattern and edge the kernel has, against a double-precision reference. The
// same executable also runs with INSIGHTMAP_KERNELS=portable (tests/model/llm.cmake), where the
// products go to OpenBLAS through the same adapter and the AVX-512-only cases skip.
#include "sgemm.hpp"
#include "insightmap/model/adamw.hpp"
#include "packed_weights.hpp"
#include "insightmap/model/param_store.hpp"
#include "vecmath_kernel.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <string>
#include <vector>

using namespace insightmap::model::kernels;

namespace {

struct Operand {
  std::vector<float> data;
  int64_t rs = 0, cs = 0;
  float at(int64_t i, int64_t j) const { return data[static_cast<size_t>(i * rs + j * cs)]; }
};

// rows x cols stored row-major (trans = false) or column-major (trans = true), with `pad` extra
// elements per line so no stride equals the size.
Operand random_operand(int64_t rows, int64_t cols, bool trans, int64_t pad, std::mt19937& rng) {
  std::normal_distribution<float> n(0.f, 1.f);
  Operand o;
  const int64_t lines = trans ? cols : rows, len = (trans ? rows : cols) + pad;
  o.data.resize(static_cast<size_t>(std::max<int64_t>(1, lines * len)));
  for (float& v : o.data) v = n(rng);
  o.rs = trans ? 1 : len;
  o.cs = trans ? len : 1;
  return o;
}

void check_product(int64_t M, int64_t N, int64_t K, bool ta, bool tb, bool accumulate, std::mt19937& rng) {
  const Operand A = random_operand(M, K, ta, 3, rng), B = random_operand(K, N, tb, 5, rng);
  const int64_t ldc = N + 7;
  std::vector<float> C(static_cast<size_t>(M * ldc), 0.f);
  std::normal_distribution<float> n(0.f, 1.f);
  for (float& v : C) v = n(rng);
  const std::vector<float> C0 = C;
  GemmArgs g;
  g.M = M;
  g.N = N;
  g.K = K;
  g.a = A.data.data();
  g.rsa = A.rs;
  g.csa = A.cs;
  g.b = B.data.data();
  g.rsb = B.rs;
  g.csb = B.cs;
  g.c = C.data();
  g.ldc = ldc;
  g.accumulate = accumulate;
  sgemm(g);
  const std::string what = std::to_string(M) + "x" + std::to_string(N) + "x" + std::to_string(K) + (ta ? " At" : "") +
                           (tb ? " Bt" : "") + (accumulate ? " +=" : "");
  for (int64_t i = 0; i < M; ++i) {
    for (int64_t j = 0; j < ldc; ++j) {
      const size_t at = static_cast<size_t>(i * ldc + j);
      if (j >= N) {  // past the row's end: untouched
        ASSERT_EQ(C[at], C0[at]) << what << " wrote outside C at (" << i << ", " << j << ")";
        continue;
      }
      double ref = accumulate ? C0[at] : 0.0;
      for (int64_t p = 0; p < K; ++p) ref += static_cast<double>(A.at(i, p)) * B.at(p, j);
      ASSERT_NEAR(C[at], ref, 1e-4 * (1.0 + std::sqrt(static_cast<double>(K)))) << what << " at (" << i << ", " << j << ")";
    }
  }
  // The same product through a B packed beforehand (the decoder's weights): bit-identical.
  std::vector<float> Cp = C0;
  g.c = Cp.data();
  const PackedB packed(K, N, B.data.data(), B.rs, B.cs);
  sgemm(g, packed);
  ASSERT_EQ(Cp, C) << what << " with B packed beforehand";
}

}  // namespace

TEST(Sgemm, MatchesADoublePrecisionReferenceForEveryEdgeAndTransposition) {
  std::mt19937 rng(3);
  // rows: below the kernel's minimum, one sliver edge, several slivers and a second M block;
  // columns: vectors, panel edges (31, 33), a second N block; depth: empty, short, a second K block.
  for (int64_t M : {1, 3, 4, 13, 97, 130})
    for (int64_t N : {1, 17, 33, 64})
      for (int64_t K : {0, 1, 19, 300})
        for (int t = 0; t < 4; ++t) check_product(M, N, K, t & 1, t & 2, (M + N + K + t) % 2 == 0, rng);
  check_product(40, 1100, 40, false, true, false, rng);  // more than one N block (1024 columns)
  check_product(24, 70, 600, true, false, true, rng);    // three K blocks
}

TEST(Sgemm, ReportsItsPathAndRejectsBadShapes) {
  const std::string path = sgemm_path();
  EXPECT_TRUE(path == "avx512" || path == "blas") << path;
  std::vector<float> a(4), b(4), c(4);
  GemmArgs g;
  g.M = 2;
  g.N = 2;
  g.K = 2;
  g.a = a.data();
  g.rsa = 2;
  g.csa = 1;
  g.b = b.data();
  g.rsb = 2;
  g.csb = 1;
  g.c = c.data();
  g.ldc = 1;  // < N
  EXPECT_THROW(sgemm(g), std::invalid_argument);
  g.ldc = 2;
  const PackedB wrong(3, 2, b.data(), 2, 1);
  EXPECT_THROW(sgemm(g, wrong), std::invalid_argument);
}

namespace {
std::vector<float> randoms(size_t n, float scale, std::mt19937& rng) {
  std::normal_distribution<float> d(0.f, scale);
  std::vector<float> v(n);
  for (float& x : v) x = d(rng);
  return v;
}
}  // namespace

TEST(Vecmath, MaskedSoftmaxMatchesTheReferenceAndZeroesMaskedKeys) {
  if (!use_avx512()) GTEST_SKIP() << "AVX-512 kernels off on this machine";
  std::mt19937 rng(5);
  for (int64_t n : {1, 15, 16, 17, 320, 1000}) {
    std::vector<float> s = randoms(static_cast<size_t>(n), 8.f, rng);
    const std::vector<float> s0 = s;
    std::vector<uint8_t> ok(static_cast<size_t>(n));
    for (int64_t j = 0; j < n; ++j) ok[static_cast<size_t>(j)] = (j % 3 != 1) || n == 1;
    const float scale = 0.35f;
    softmax_masked_avx512(s.data(), ok.data(), n, scale);
    double mx = -1e300, sum = 0;
    for (int64_t j = 0; j < n; ++j)
      if (ok[static_cast<size_t>(j)]) mx = std::max(mx, static_cast<double>(scale) * s0[static_cast<size_t>(j)]);
    for (int64_t j = 0; j < n; ++j)
      if (ok[static_cast<size_t>(j)]) sum += std::exp(scale * s0[static_cast<size_t>(j)] - mx);
    for (int64_t j = 0; j < n; ++j) {
      const size_t i = static_cast<size_t>(j);
      if (!ok[i]) {
        ASSERT_EQ(s[i], 0.f) << "masked key " << j << " of " << n;
        continue;
      }
      const double ref = std::exp(scale * s0[i] - mx) / sum;
      ASSERT_NEAR(s[i], ref, 2e-7 + 3e-6 * ref) << j << " of " << n;
    }
  }
}

TEST(Vecmath, SoftmaxLogSumExpAndSwiGluMatchTheReference) {
  if (!use_avx512()) GTEST_SKIP() << "AVX-512 kernels off on this machine";
  std::mt19937 rng(6);
  for (int64_t n : {3, 16, 2049}) {
    // wide range, including arguments whose exp under- or overflows without the max shift
    std::vector<float> x = randoms(static_cast<size_t>(n), 30.f, rng), p(static_cast<size_t>(n));
    const float lse = softmax_lse_avx512(p.data(), x.data(), n);
    double mx = -1e300, sum = 0;
    for (float v : x) mx = std::max(mx, static_cast<double>(v));
    for (float v : x) sum += std::exp(v - mx);
    EXPECT_NEAR(lse, std::log(sum) + mx, 1e-5 * (1 + std::abs(mx)));
    for (size_t i = 0; i < x.size(); ++i) ASSERT_NEAR(p[i], std::exp(x[i] - mx) / sum, 2e-7 + 3e-6 * p[i]);

    const std::vector<float> g = randoms(static_cast<size_t>(n), 6.f, rng), u = randoms(static_cast<size_t>(n), 1.f, rng),
                             dh = randoms(static_cast<size_t>(n), 1.f, rng);
    std::vector<float> h(static_cast<size_t>(n)), dg(static_cast<size_t>(n)), du(static_cast<size_t>(n));
    silu_mul_avx512(h.data(), g.data(), u.data(), n);
    silu_mul_backward_avx512(dg.data(), du.data(), dh.data(), g.data(), u.data(), n);
    for (size_t i = 0; i < g.size(); ++i) {
      const double s = 1.0 / (1.0 + std::exp(-static_cast<double>(g[i])));
      const double silu = g[i] * s;
      ASSERT_NEAR(h[i], silu * u[i], 1e-6 * (1 + std::abs(silu * u[i]))) << g[i];
      ASSERT_NEAR(du[i], dh[i] * silu, 1e-6 * (1 + std::abs(dh[i] * silu))) << g[i];
      const double dgr = dh[i] * u[i] * s * (1 + g[i] * (1 - s));
      ASSERT_NEAR(dg[i], dgr, 1e-6 * (1 + std::abs(dgr))) << g[i];
    }
  }
}

TEST(Vecmath, SoftmaxBackwardMatchesTheReference) {
  if (!use_avx512()) GTEST_SKIP() << "AVX-512 kernels off on this machine";
  std::mt19937 rng(8);
  for (int64_t n : {1, 15, 16, 33, 320}) {
    std::vector<float> p = randoms(static_cast<size_t>(n), 1.f, rng), d = randoms(static_cast<size_t>(n), 2.f, rng);
    for (float& x : p) x = std::abs(x);
    if (n > 2) p[1] = 0.f;  // a masked key: its gradient must be exactly 0
    const std::vector<float> d0 = d;
    const float scale = 0.177f;
    softmax_backward_avx512(d.data(), p.data(), n, scale);
    double dot = 0;
    for (int64_t j = 0; j < n; ++j) dot += static_cast<double>(p[static_cast<size_t>(j)]) * d0[static_cast<size_t>(j)];
    for (int64_t j = 0; j < n; ++j) {
      const size_t i = static_cast<size_t>(j);
      const double ref = scale * p[i] * (d0[i] - dot);
      ASSERT_NEAR(d[i], ref, 1e-6 * (1 + std::abs(ref))) << j << " of " << n;
    }
    if (n > 2) {
      EXPECT_EQ(d[1], 0.f);
    }
  }
}

// AdamW::step on whichever path this machine runs (test_kernels_portable forces the Eigen one),
// over tensors cut into several chunks and a frozen one, against double arithmetic.
TEST(AdamWStep, MatchesADoubleReferenceOnEitherPath) {
  using insightmap::model::AdamW;
  using insightmap::model::AdamWConfig;
  using insightmap::model::ParamStore;
  ParamStore ps;
  const auto w = ps.declare("w", {70, 500});  // 35,000 floats: three chunks, the last partial
  const auto b = ps.declare("b", {33});
  const auto f = ps.declare("frozen", {5}, false);
  ps.finalize();
  std::mt19937 rng(9);
  for (auto id : {w, b, f}) {
    const size_t n = ps.info(id).size;
    const std::vector<float> v0 = randoms(n, 1.f, rng), g0 = randoms(n, 1.f, rng);
    std::copy(v0.begin(), v0.end(), ps.value(id));
    std::copy(g0.begin(), g0.end(), ps.grad(id));
  }
  const std::vector<float> start = ps.values();
  AdamWConfig c;
  c.lr = 1e-3f;
  c.eps = 1e-8f;
  c.weight_decay = 0.1f;
  c.decay_1d = false;
  AdamW opt(ps, c);
  std::vector<double> m(start.size(), 0.0), v(start.size(), 0.0), ref(start.begin(), start.end());
  for (int t = 1; t <= 3; ++t) {
    opt.step(ps);
    for (auto id : {w, b}) {
      const auto& inf = ps.info(id);
      const double keep = id == w ? 1.0 - static_cast<double>(c.lr) * c.weight_decay : 1.0;
      for (size_t k = 0; k < inf.size; ++k) {
        const size_t i = inf.offset + k;
        const double g = ps.grad(id)[k];
        m[i] = c.beta1 * m[i] + (1.0 - c.beta1) * g;
        v[i] = c.beta2 * v[i] + (1.0 - c.beta2) * g * g;
        const double bc1 = 1.0 - std::pow(static_cast<double>(c.beta1), t);
        const double bc2 = 1.0 - std::pow(static_cast<double>(c.beta2), t);
        ref[i] = ref[i] * keep - c.lr / bc1 * m[i] / (std::sqrt(v[i]) / std::sqrt(bc2) + c.eps);
      }
    }
  }
  const ParamStore& cps = ps;
  for (auto id : {w, b}) {
    const auto& inf = cps.info(id);
    for (size_t k = 0; k < inf.size; ++k) {
      const size_t i = inf.offset + k;
      ASSERT_NEAR(cps.value(id)[k], ref[i], 1e-6 * (1 + std::abs(ref[i]))) << inf.name << "[" << k << "]";
      ASSERT_NEAR(opt.first_moment()[i], m[i], 1e-6 * (1 + std::abs(m[i])));
      ASSERT_NEAR(opt.second_moment()[i], v[i], 1e-6 * (1 + v[i]));
    }
  }
  for (size_t k = 0; k < 5; ++k) EXPECT_EQ(cps.value(f)[k], start[cps.info(f).offset + k]) << "frozen moved";
}

// Products of 1-3 rows through bfloat16 weight copies (packed_weights.hpp), on whichever path this
// machine runs: exact against a double reference over the *rounded* weights (each rounded to
// nearest even, so within 2^-8 of the float32 one, relative), for output counts that are not multiples of the
// kernel's 4-column tile and inner sizes that are not multiples of 16, with and without bias, on one
// thread and split over two.
TEST(Bf16Weights, FewRowProductsMatchADoubleReferenceOverTheRoundedWeights) {
  using insightmap::model::Mat;
  using insightmap::model::ParamStore;
  namespace detail = insightmap::model::detail;
  for (const auto& [n, k] : std::vector<std::pair<int64_t, int64_t>>{{1, 1}, {7, 5}, {37, 300}, {130, 33}, {1030, 257}}) {
    ParamStore ps;
    const auto w = ps.declare("w", {n, k});
    const auto b = ps.declare("b", {n});
    ps.finalize();
    std::mt19937 rng(static_cast<unsigned>(n * 1000 + k));
    const std::vector<float> wv = randoms(static_cast<size_t>(n * k), 1.f, rng), bv = randoms(static_cast<size_t>(n), 1.f, rng);
    std::copy(wv.begin(), wv.end(), ps.value(w));
    std::copy(bv.begin(), bv.end(), ps.value(b));
    detail::PackedWeights pw;
    pw.refresh(ps, {w}, {w});
    const uint16_t* h = pw.find_bf16(w);
    ASSERT_NE(h, nullptr);
    for (int64_t i = 0; i < n * k; ++i) {
      uint32_t u = static_cast<uint32_t>(h[i]) << 16;
      float r;
      std::memcpy(&r, &u, sizeof r);
      ASSERT_LE(std::abs(r - wv[static_cast<size_t>(i)]), std::ldexp(std::abs(wv[static_cast<size_t>(i)]), -8))
          << "weight " << i << " is not rounded to nearest";
    }
    for (int threads : {1, 2})
      for (int64_t m = 1; m <= 3; ++m)
        for (bool with_bias : {false, true}) {
          Mat x(m, k), y(m, n);
          const std::vector<float> xv = randoms(static_cast<size_t>(m * k), 1.f, rng);
          std::copy(xv.begin(), xv.end(), x.data());
          omp_set_num_threads(threads);
          detail::linear_forward(y, x, ps, w, with_bias ? ps.value(b) : nullptr, &pw, /*bf16=*/true);
          for (int64_t r = 0; r < m; ++r)
            for (int64_t j = 0; j < n; ++j) {
              double ref = with_bias ? bv[static_cast<size_t>(j)] : 0.0, mag = std::abs(ref);
              for (int64_t p = 0; p < k; ++p) {
                uint32_t u = static_cast<uint32_t>(h[j * k + p]) << 16;
                float wr;
                std::memcpy(&wr, &u, sizeof wr);
                ref += static_cast<double>(x(r, p)) * wr;
                mag += std::abs(static_cast<double>(x(r, p)) * wr);
              }
              ASSERT_NEAR(y(r, j), ref, 1e-6 * mag + 1e-6)
                  << "n " << n << " k " << k << " m " << m << " row " << r << " col " << j << " threads " << threads;
            }
        }
    omp_set_num_threads(2);
    // without a copy the same call reads the float32 weight
    detail::PackedWeights plain;
    plain.refresh(ps, {w}, {});
    EXPECT_EQ(plain.find_bf16(w), nullptr);
  }
}
