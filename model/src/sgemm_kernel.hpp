// Private: the AVX-512 kernel's entry points (sgemm_avx512.cpp), to be called only where the CPU
// has AVX-512F; everything else calls sgemm.hpp. Plain declarations and <cstdint> alone, because
// sgemm_avx512.cpp (compiled for AVX-512) includes this header and no other.
#pragma once

#include <cstdint>

namespace insightmap::model::kernels {

// C (M x N, row-major, row stride ldc) = op(A) * op(B), or C += op(A) * op(B) with accumulate.
// A is M x K with element (i, p) at a[i * rsa + p * csa]; B is K x N with element (p, j) at
// b[p * rsb + j * csb]: any strides, so transposed operands and sub-blocks need no copies.
struct GemmArgs {
  int64_t M = 0, N = 0, K = 0;
  const float* a = nullptr;
  int64_t rsa = 0, csa = 0;
  const float* b = nullptr;
  int64_t rsb = 0, csb = 0;
  float* c = nullptr;
  int64_t ldc = 0;
  bool accumulate = false;
};

// pa and pb: 64-byte aligned scratch of at least kPackA and kPackB floats.
inline constexpr int64_t kPackA = 96 * 256, kPackB = 256 * 1024;
void sgemm_avx512(const GemmArgs& g, float* pa, float* pb);

// B packed once for many products: packed_b_floats(K, N) floats, 64-byte aligned.
int64_t packed_b_floats(int64_t K, int64_t N);
void pack_b_avx512(int64_t K, int64_t N, const float* b, int64_t rsb, int64_t csb, float* out);
// As sgemm_avx512 with B taken from packed_b (g.b is not read).
void sgemm_avx512_packed_b(const GemmArgs& g, const float* packed_b, float* pa);

}  // namespace insightmap::model::kernels
