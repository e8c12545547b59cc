// AVX-512 element-wise kernels (declared in vecmath_kernel.hpp); compiled for AVX-512 alone, with the
// same rules as sgemm_avx512.cpp: no standard-library header, nothing inline with external linkage.
// GCC 12's _mm512_undefined_ps (used by the lane shuffles) reads a variable initialised with itself.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <immintrin.h>
#pragma GCC diagnostic pop

#include "vecmath_kernel.hpp"

namespace insightmap::model::kernels {
namespace {

inline __mmask16 lanes(int64_t n) {
  return n >= 16 ? static_cast<__mmask16>(0xFFFF) : n <= 0 ? 0 : static_cast<__mmask16>((1u << n) - 1u);
}

// exp(x): x = n ln2 + r with |r| <= ln2 / 2, exp(r) by Cephes' expf polynomial, times 2^n by
// scalef (which also gives 0 below the float range and +inf above it).
inline __m512 exp16(__m512 x) {
  x = _mm512_max_ps(x, _mm512_set1_ps(-104.f));
  x = _mm512_min_ps(x, _mm512_set1_ps(88.8f));
  const __m512 n = _mm512_roundscale_ps(_mm512_mul_ps(x, _mm512_set1_ps(1.44269504088896341f)),
                                        _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512 r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693359375f), x);
  r = _mm512_fnmadd_ps(n, _mm512_set1_ps(-2.12194440e-4f), r);
  __m512 p = _mm512_set1_ps(1.9875691500e-4f);
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.3981999507e-3f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(8.3334519073e-3f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(4.1665795894e-2f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.6666665459e-1f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(5.0000001201e-1f));
  p = _mm512_fmadd_ps(p, _mm512_mul_ps(r, r), _mm512_add_ps(r, _mm512_set1_ps(1.f)));
  return _mm512_scalef_ps(p, n);
}

inline __m512 sigmoid16(__m512 g) {
  const __m512 one = _mm512_set1_ps(1.f);
  return _mm512_div_ps(one, _mm512_add_ps(one, exp16(_mm512_sub_ps(_mm512_setzero_ps(), g))));
}

}  // namespace

void softmax_masked_avx512(float* s, const uint8_t* allowed, int64_t n, float scale) {
  const __m512 sc = _mm512_set1_ps(scale), ninf = _mm512_set1_ps(-__builtin_inff());
  __m512 mx = ninf;
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    const __mmask16 ok = _mm512_mask_cmpneq_epi32_mask(
        in, _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(in, allowed + j)), _mm512_setzero_si512());
    mx = _mm512_mask_max_ps(mx, ok, mx, _mm512_mul_ps(_mm512_maskz_loadu_ps(in, s + j), sc));
  }
  const __m512 m = _mm512_set1_ps(_mm512_reduce_max_ps(mx));
  __m512 sum = _mm512_setzero_ps();
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    const __mmask16 ok = _mm512_mask_cmpneq_epi32_mask(
        in, _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(in, allowed + j)), _mm512_setzero_si512());
    const __m512 e = _mm512_maskz_mov_ps(ok, exp16(_mm512_fmsub_ps(_mm512_maskz_loadu_ps(in, s + j), sc, m)));
    sum = _mm512_add_ps(sum, e);
    _mm512_mask_storeu_ps(s + j, in, e);
  }
  const __m512 inv = _mm512_set1_ps(1.f / _mm512_reduce_add_ps(sum));
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    _mm512_mask_storeu_ps(s + j, in, _mm512_mul_ps(_mm512_maskz_loadu_ps(in, s + j), inv));
  }
}

float softmax_lse_avx512(float* p, const float* x, int64_t n) {
  __m512 mx = _mm512_set1_ps(-__builtin_inff());
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    mx = _mm512_mask_max_ps(mx, in, mx, _mm512_maskz_loadu_ps(in, x + j));
  }
  const float mxs = _mm512_reduce_max_ps(mx);
  const __m512 m = _mm512_set1_ps(mxs);
  __m512 sum = _mm512_setzero_ps();
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    const __m512 e = _mm512_maskz_mov_ps(in, exp16(_mm512_sub_ps(_mm512_maskz_loadu_ps(in, x + j), m)));
    sum = _mm512_add_ps(sum, e);
    _mm512_mask_storeu_ps(p + j, in, e);
  }
  const float total = _mm512_reduce_add_ps(sum);
  const __m512 inv = _mm512_set1_ps(1.f / total);
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    _mm512_mask_storeu_ps(p + j, in, _mm512_mul_ps(_mm512_maskz_loadu_ps(in, p + j), inv));
  }
  return __builtin_logf(total) + mxs;
}

void silu_mul_avx512(float* h, const float* g, const float* u, int64_t n) {
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    const __m512 gv = _mm512_maskz_loadu_ps(in, g + j);
    _mm512_mask_storeu_ps(h + j, in, _mm512_mul_ps(_mm512_mul_ps(gv, sigmoid16(gv)), _mm512_maskz_loadu_ps(in, u + j)));
  }
}

void silu_mul_backward_avx512(float* dg, float* du, const float* dh, const float* g, const float* u, int64_t n) {
  const __m512 one = _mm512_set1_ps(1.f);
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    const __m512 gv = _mm512_maskz_loadu_ps(in, g + j), dhv = _mm512_maskz_loadu_ps(in, dh + j);
    const __m512 s = sigmoid16(gv);
    _mm512_mask_storeu_ps(du + j, in, _mm512_mul_ps(dhv, _mm512_mul_ps(gv, s)));
    const __m512 d = _mm512_fmadd_ps(gv, _mm512_sub_ps(one, s), one);  // 1 + g (1 - s)
    _mm512_mask_storeu_ps(dg + j, in, _mm512_mul_ps(_mm512_mul_ps(dhv, _mm512_maskz_loadu_ps(in, u + j)), _mm512_mul_ps(s, d)));
  }
}

void softmax_backward_avx512(float* d, const float* p, int64_t n, float scale) {
  __m512 acc = _mm512_setzero_ps();
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    acc = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(in, p + j), _mm512_maskz_loadu_ps(in, d + j), acc);
  }
  const __m512 dot = _mm512_set1_ps(_mm512_reduce_add_ps(acc)), vs = _mm512_set1_ps(scale);
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    const __m512 pv = _mm512_maskz_loadu_ps(in, p + j);
    const __m512 dv = _mm512_sub_ps(_mm512_maskz_loadu_ps(in, d + j), dot);
    _mm512_mask_storeu_ps(d + j, in, _mm512_mul_ps(_mm512_mul_ps(pv, dv), vs));
  }
}

void adamw_avx512(float* p, float* m, float* v, const float* g, int64_t n, float b1, float b2, float step,
                  float bc2_sqrt, float eps, float keep) {
  const __m512 vb1 = _mm512_set1_ps(b1), vb2 = _mm512_set1_ps(b2), c1 = _mm512_set1_ps(1.f - b1),
               c2 = _mm512_set1_ps(1.f - b2), vstep = _mm512_set1_ps(step), vbc = _mm512_set1_ps(bc2_sqrt),
               veps = _mm512_set1_ps(eps), vkeep = _mm512_set1_ps(keep);
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 in = lanes(n - j);
    const __m512 gv = _mm512_maskz_loadu_ps(in, g + j);
    const __m512 mv = _mm512_add_ps(_mm512_mul_ps(vb1, _mm512_maskz_loadu_ps(in, m + j)), _mm512_mul_ps(c1, gv));
    const __m512 vv =
        _mm512_add_ps(_mm512_mul_ps(vb2, _mm512_maskz_loadu_ps(in, v + j)), _mm512_mul_ps(c2, _mm512_mul_ps(gv, gv)));
    const __m512 den = _mm512_add_ps(_mm512_div_ps(_mm512_sqrt_ps(vv), vbc), veps);
    const __m512 pv = _mm512_sub_ps(_mm512_mul_ps(_mm512_maskz_loadu_ps(in, p + j), vkeep),
                                    _mm512_div_ps(_mm512_mul_ps(vstep, mv), den));
    _mm512_mask_storeu_ps(m + j, in, mv);
    _mm512_mask_storeu_ps(v + j, in, vv);
    _mm512_mask_storeu_ps(p + j, in, pv);
  }
}

namespace {

// 16 bfloat16 values widened to float32 (exact: a bfloat16 is the upper half of a float32).
inline __m512 widen_bf16(const uint16_t* p, __mmask16 in) {
  const __m256i h = _mm256_maskz_loadu_epi16(in, p);
  return _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(h), 16));
}

// The four sums of all lanes of a, b, c and d, in that order.
inline __m128 sum4(__m512 a, __m512 b, __m512 c, __m512 d) {
  // 128-bit quarters: ab = [a0+a2, a1+a3, b0+b2, b1+b3], cd likewise, then s = [a, b, c, d] partials
  const __m512 ab = _mm512_add_ps(_mm512_shuffle_f32x4(a, b, 0x44), _mm512_shuffle_f32x4(a, b, 0xEE));
  const __m512 cd = _mm512_add_ps(_mm512_shuffle_f32x4(c, d, 0x44), _mm512_shuffle_f32x4(c, d, 0xEE));
  __m512 s = _mm512_add_ps(_mm512_shuffle_f32x4(ab, cd, 0x88), _mm512_shuffle_f32x4(ab, cd, 0xDD));
  s = _mm512_add_ps(s, _mm512_shuffle_ps(s, s, _MM_SHUFFLE(2, 3, 0, 1)));
  s = _mm512_add_ps(s, _mm512_shuffle_ps(s, s, _MM_SHUFFLE(1, 0, 3, 2)));
  const __m512i first = _mm512_setr_epi32(0, 4, 8, 12, 0, 4, 8, 12, 0, 4, 8, 12, 0, 4, 8, 12);
  return _mm512_castps512_ps128(_mm512_permutexvar_ps(first, s));
}

// MR rows of x against NC consecutive weight rows starting at row j.
template <int MR, int NC>
inline void gemv_bf16_tile(float* y, int64_t ldy, const float* x, int64_t ldx, const uint16_t* w, int64_t k,
                           int64_t j) {
  __m512 acc[MR][NC];
  for (int r = 0; r < MR; ++r)
    for (int c = 0; c < NC; ++c) acc[r][c] = _mm512_setzero_ps();
  for (int64_t p = 0; p < k; p += 16) {
    const __mmask16 in = lanes(k - p);
    __m512 wv[NC];
    for (int c = 0; c < NC; ++c) wv[c] = widen_bf16(w + (j + c) * k + p, in);
    for (int r = 0; r < MR; ++r) {
      const __m512 xv = _mm512_maskz_loadu_ps(in, x + r * ldx + p);
      for (int c = 0; c < NC; ++c) acc[r][c] = _mm512_fmadd_ps(xv, wv[c], acc[r][c]);
    }
  }
  for (int r = 0; r < MR; ++r) {
    if constexpr (NC == 4) {
      _mm_storeu_ps(y + r * ldy + j, sum4(acc[r][0], acc[r][1], acc[r][2], acc[r][3]));
    } else {
      for (int c = 0; c < NC; ++c) {
        alignas(64) float t[16];
        _mm512_store_ps(t, acc[r][c]);
        float v = 0;
        for (float e : t) v += e;
        y[r * ldy + j + c] = v;
      }
    }
  }
}

template <int MR>
inline void gemv_bf16_rows(float* y, int64_t ldy, const float* x, int64_t ldx, const uint16_t* w, int64_t k,
                           int64_t j0, int64_t j1) {
  int64_t j = j0;
  for (; j + 4 <= j1; j += 4) gemv_bf16_tile<MR, 4>(y, ldy, x, ldx, w, k, j);
  for (; j < j1; ++j) gemv_bf16_tile<MR, 1>(y, ldy, x, ldx, w, k, j);
}

}  // namespace

void gemv_bf16_avx512(float* y, int64_t ldy, const float* x, int64_t ldx, int64_t m, const uint16_t* w, int64_t k,
                      int64_t j0, int64_t j1) {
  for (int64_t r = 0; r < m; r += 3) {
    float* yr = y + r * ldy;
    const float* xr = x + r * ldx;
    if (m - r >= 3)
      gemv_bf16_rows<3>(yr, ldy, xr, ldx, w, k, j0, j1);
    else if (m - r == 2)
      gemv_bf16_rows<2>(yr, ldy, xr, ldx, w, k, j0, j1);
    else
      gemv_bf16_rows<1>(yr, ldy, xr, ldx, w, k, j0, j1);
  }
}

}  // namespace insightmap::model::kernels
