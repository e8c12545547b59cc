#include "sgemm.hpp"

#include <cblas.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <new>
#include <stdexcept>
#include <string>
#include <vector>

namespace insightmap::model::kernels {

namespace {

float* aligned_floats(int64_t n) {
  // aligned_alloc wants a size that is a multiple of the alignment
  const size_t bytes = (static_cast<size_t>(n) * sizeof(float) + 63) / 64 * 64;
  auto* p = static_cast<float*>(std::aligned_alloc(64, bytes ? bytes : 64));
  if (!p) throw std::bad_alloc();
  return p;
}

struct Scratch {
  struct Free {
    void operator()(float* p) const { std::free(p); }
  };
  std::unique_ptr<float, Free> a{aligned_floats(kPackA)};
  std::unique_ptr<float, Free> b{aligned_floats(kPackB)};
};

Scratch& scratch() {
  thread_local Scratch s;
  return s;
}

void check(const GemmArgs& g) {
  if (g.M < 0 || g.N < 0 || g.K < 0)
    throw std::invalid_argument("sgemm: negative size " + std::to_string(g.M) + "x" + std::to_string(g.N) + "x" +
                                std::to_string(g.K));
  if (g.M > 0 && g.N > 0 && g.ldc < g.N)
    throw std::invalid_argument("sgemm: ldc " + std::to_string(g.ldc) + " < N " + std::to_string(g.N));
}

// Sizes for which no product is computed: nothing to write, or (K = 0) C = 0 unless accumulating.
bool trivial(const GemmArgs& g) {
  if (g.M == 0 || g.N == 0) return true;
  if (g.K > 0) return false;
  if (!g.accumulate)
    for (int64_t i = 0; i < g.M; ++i) std::memset(g.c + i * g.ldc, 0, static_cast<size_t>(g.N) * sizeof(float));
  return true;
}

// One operand as CBLAS sees it: row-major with leading dimension ld, possibly transposed. Strides
// with neither unit are copied into `copy` first.
struct BlasOperand {
  const float* p;
  CBLAS_TRANSPOSE trans;
  int64_t ld;
};
BlasOperand blas_operand(const float* x, int64_t rows, int64_t cols, int64_t rs, int64_t cs, std::vector<float>& copy) {
  if (cs == 1 && rs >= cols) return {x, CblasNoTrans, rs};
  if (rs == 1 && cs >= rows) return {x, CblasTrans, cs};
  copy.resize(static_cast<size_t>(rows * cols));
  for (int64_t i = 0; i < rows; ++i)
    for (int64_t j = 0; j < cols; ++j) copy[static_cast<size_t>(i * cols + j)] = x[i * rs + j * cs];
  return {copy.data(), CblasNoTrans, cols > 0 ? cols : 1};
}

void sgemm_blas(const GemmArgs& g) {
  const float beta = g.accumulate ? 1.f : 0.f;
  if (g.M == 1 && (g.rsb == 1 || g.csb == 1)) {  // a row vector times B: one matrix-vector product
    if (g.csb == 1)
      cblas_sgemv(CblasRowMajor, CblasTrans, static_cast<int>(g.K), static_cast<int>(g.N), 1.f, g.b,
                  static_cast<int>(std::max<int64_t>(g.rsb, g.N)), g.a, static_cast<int>(g.csa), beta, g.c, 1);
    else
      cblas_sgemv(CblasRowMajor, CblasNoTrans, static_cast<int>(g.N), static_cast<int>(g.K), 1.f, g.b,
                  static_cast<int>(std::max<int64_t>(g.csb, g.K)), g.a, static_cast<int>(g.csa), beta, g.c, 1);
    return;
  }
  std::vector<float> ca, cb;
  const BlasOperand A = blas_operand(g.a, g.M, g.K, g.rsa, g.csa, ca);
  const BlasOperand B = blas_operand(g.b, g.K, g.N, g.rsb, g.csb, cb);
  cblas_sgemm(CblasRowMajor, A.trans, B.trans, static_cast<int>(g.M), static_cast<int>(g.N), static_cast<int>(g.K),
              1.f, A.p, static_cast<int>(A.ld), B.p, static_cast<int>(B.ld), beta, g.c,
              static_cast<int>(g.ldc));
}

}  // namespace

bool use_avx512() {
  static const bool on = [] {
    const char* env = std::getenv("INSIGHTMAP_KERNELS");
    if (env && std::strcmp(env, "portable") == 0) return false;
    if (env && *env && std::strcmp(env, "auto") != 0)
      throw std::invalid_argument(std::string("INSIGHTMAP_KERNELS='") + env + "'; valid: auto, portable");
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
           __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("fma");
  }();
  return on;
}

const char* sgemm_path() { return use_avx512() ? "avx512" : "blas"; }

void sgemm(const GemmArgs& g) {
  check(g);
  if (trivial(g)) return;
  if (g.M >= kMinKernelRows && use_avx512())
    sgemm_avx512(g, scratch().a.get(), scratch().b.get());
  else
    sgemm_blas(g);
}

PackedB::PackedB(int64_t K, int64_t N, const float* b, int64_t rsb, int64_t csb) : K_(K), N_(N) {
  if (K < 0 || N < 0) throw std::invalid_argument("PackedB: negative size " + std::to_string(K) + "x" + std::to_string(N));
  if (!use_avx512() || K == 0 || N == 0) return;
  data_.reset(aligned_floats(packed_b_floats(K, N)));
  pack_b_avx512(K, N, b, rsb, csb, data_.get());
}

void PackedB::repack(const float* b, int64_t rsb, int64_t csb) {
  if (data_) pack_b_avx512(K_, N_, b, rsb, csb, data_.get());
}

void sgemm(const GemmArgs& g, const PackedB& packed) {
  check(g);
  if (packed.rows() != g.K || packed.cols() != g.N)
    throw std::invalid_argument("sgemm: packed B is " + std::to_string(packed.rows()) + "x" +
                                std::to_string(packed.cols()) + ", the product needs " + std::to_string(g.K) + "x" +
                                std::to_string(g.N));
  if (trivial(g)) return;
  if (g.M >= kMinKernelRows && !packed.empty())
    sgemm_avx512_packed_b(g, packed.data(), scratch().a.get());
  else
    sgemm(g);
}

}  // namespace insightmap::model::kernels
