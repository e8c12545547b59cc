// Private: the AVX-512 element-wise kernels and the bfloat16-weight product of decoding
// (vecmath_avx512.cpp), to be called only where kernels::use_avx512() (sgemm.hpp) is true; ops.cpp
// and packed_weights.cpp hold the portable versions beside the calls.
// Plain declarations and <cstdint> alone, as sgemm_kernel.hpp. exp is a degree-6 polynomial after
// range reduction (Cephes' expf scheme): within 2 ulp of std::exp over the float range.
#pragma once

#include <cstdint>

namespace insightmap::model::kernels {

// s[0, n) = softmax(scale * s) over the entries with allowed[j] != 0; the others become exactly 0.
// At least one entry must be allowed.
void softmax_masked_avx512(float* s, const uint8_t* allowed, int64_t n, float scale);
// p[0, n) = softmax(x); returns log(sum_j exp(x_j)) (the log-sum-exp).
float softmax_lse_avx512(float* p, const float* x, int64_t n);
// h = silu(g) * u, silu(g) = g / (1 + exp(-g)).
void silu_mul_avx512(float* h, const float* g, const float* u, int64_t n);
// du = dh * silu(g); dg = dh * u * s * (1 + g (1 - s)) with s = sigmoid(g).
void silu_mul_backward_avx512(float* dg, float* du, const float* dh, const float* g, const float* u, int64_t n);
// Softmax backward of one row: on entry d holds dL/dp, on exit scale * p * (d - sum_j p_j d_j).
void softmax_backward_avx512(float* d, const float* p, int64_t n, float scale);
// One AdamW update of n elements, in the order of AdamW::step's portable path:
// m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2;  p = p keep - step m / (sqrt(v) / bc2_sqrt + eps).
// y[r * ldy + j] = sum_p x[r * ldx + p] * w[j * k + p] for r < m and j in [j0, j1): a product of a
// few rows with a weight stored as bfloat16 (the upper 16 bits of a float32), widened exactly to
// float32 and accumulated in float32. Rows of y in that range are overwritten.
void gemv_bf16_avx512(float* y, int64_t ldy, const float* x, int64_t ldx, int64_t m, const uint16_t* w, int64_t k,
                      int64_t j0, int64_t j1);
void adamw_avx512(float* p, float* m, float* v, const float* g, int64_t n, float b1, float b2, float step,
                  float bc2_sqrt, float eps, float keep);

}  // namespace insightmap::model::kernels
