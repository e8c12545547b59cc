// The AVX-512 single-precision GEMM (declared in sgemm_kernel.hpp). This file alone is compiled with
// -mavx512f -mfma (model/base.cmake) and runs only after sgemm.cpp has checked the CPU. It includes
// no standard-library header and defines nothing inline with external linkage: an inline function
// compiled here with AVX-512 enabled could otherwise be picked by the linker for portable callers.
//
// Scheme (the classic packed GEMM): B is packed in K blocks of kKc rows and N blocks of kNc columns
// into panels of kNr columns, A in M blocks of kMc rows into slivers of kMr rows, each zero-padded
// to a whole panel/sliver; a 12 x 32 register tile (24 accumulators) then runs over each pair, its
// edge rows and columns written under masks.
#include <immintrin.h>

#include "sgemm_kernel.hpp"

namespace insightmap::model::kernels {
namespace {

constexpr int kMr = 12, kNr = 32, kKc = 256, kMc = 96, kNc = 1024;
static_assert(kMc % kMr == 0 && kNc % kNr == 0, "blocks hold whole slivers and panels");
static_assert(kMc * kKc <= kPackA && kKc * kNc <= kPackB, "scratch sizes in sgemm.hpp");

inline int64_t min64(int64_t a, int64_t b) { return a < b ? a : b; }

inline __mmask16 lanes(int64_t n) { return n >= 16 ? static_cast<__mmask16>(0xFFFF) : n <= 0 ? 0 : static_cast<__mmask16>((1u << n) - 1u); }

// In-register transpose of a 16 x 16 block: r[i] lane j becomes r[j] lane i.
inline void transpose16(__m512 r[16]) {
  __m512 t[16];
#pragma GCC unroll 8
  for (int i = 0; i < 16; i += 2) {
    t[i] = _mm512_unpacklo_ps(r[i], r[i + 1]);
    t[i + 1] = _mm512_unpackhi_ps(r[i], r[i + 1]);
  }
  // t[i], t[i+1] now hold 2 x 2 transposed pairs; combine pairs of pairs.
#pragma GCC unroll 4
  for (int i = 0; i < 16; i += 4) {
    r[i] = _mm512_castpd_ps(_mm512_unpacklo_pd(_mm512_castps_pd(t[i]), _mm512_castps_pd(t[i + 2])));
    r[i + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(_mm512_castps_pd(t[i]), _mm512_castps_pd(t[i + 2])));
    r[i + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(_mm512_castps_pd(t[i + 1]), _mm512_castps_pd(t[i + 3])));
    r[i + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(_mm512_castps_pd(t[i + 1]), _mm512_castps_pd(t[i + 3])));
  }
  // Within each 128-bit lane, rows i..i+3 are now transposed; shuffle the four 128-bit lanes.
#pragma GCC unroll 2
  for (int i = 0; i < 4; ++i) {
    t[i] = _mm512_shuffle_f32x4(r[i], r[i + 4], 0x88);
    t[i + 4] = _mm512_shuffle_f32x4(r[i], r[i + 4], 0xDD);
    t[i + 8] = _mm512_shuffle_f32x4(r[i + 8], r[i + 12], 0x88);
    t[i + 12] = _mm512_shuffle_f32x4(r[i + 8], r[i + 12], 0xDD);
  }
#pragma GCC unroll 4
  for (int i = 0; i < 4; ++i) {
    r[i] = _mm512_shuffle_f32x4(t[i], t[i + 8], 0x88);
    r[i + 8] = _mm512_shuffle_f32x4(t[i], t[i + 8], 0xDD);
    r[i + 4] = _mm512_shuffle_f32x4(t[i + 4], t[i + 12], 0x88);
    r[i + 12] = _mm512_shuffle_f32x4(t[i + 4], t[i + 12], 0xDD);
  }
}

// pa: slivers of kMr rows, sliver s at pa + s * kc, element (i, p) of a sliver at [p * kMr + i];
// rows past the edge are zero.
void pack_a(int64_t mc, int64_t kc, const float* a, int64_t rsa, int64_t csa, float* pa) {
  const __mmask16 sliver = lanes(kMr);
  for (int64_t s = 0; s < mc; s += kMr) {
    const int64_t mr = min64(kMr, mc - s);
    float* dst = pa + s * kc;
    if (csa == 1) {  // rows contiguous along p: 16 x 16 blocks transposed in registers
      for (int64_t p = 0; p < kc; p += 16) {
        const __mmask16 mp = lanes(kc - p);
        __m512 r[16];
#pragma GCC unroll 16
        for (int i = 0; i < 16; ++i)
          r[i] = i < mr ? _mm512_maskz_loadu_ps(mp, a + (s + i) * rsa + p) : _mm512_setzero_ps();
        transpose16(r);
        const int64_t n = min64(16, kc - p);
        for (int64_t q = 0; q < n; ++q) _mm512_mask_storeu_ps(dst + (p + q) * kMr, sliver, r[q]);
      }
    } else if (rsa == 1) {  // columns contiguous (A is a transpose): one masked copy per column
      const __mmask16 m = lanes(mr);
      for (int64_t p = 0; p < kc; ++p) _mm512_mask_storeu_ps(dst + p * kMr, sliver, _mm512_maskz_loadu_ps(m, a + s + p * csa));
    } else {
      for (int64_t p = 0; p < kc; ++p)
        for (int64_t i = 0; i < kMr; ++i) dst[p * kMr + i] = i < mr ? a[(s + i) * rsa + p * csa] : 0.f;
    }
  }
}

// pb: panels of kNr columns, panel q at pb + q * kNr * kc, element (p, j) of a panel at [p * kNr + j].
void pack_b(int64_t kc, int64_t nc, const float* b, int64_t rsb, int64_t csb, float* pb) {
  for (int64_t j0 = 0; j0 < nc; j0 += kNr) {
    const int64_t nr = min64(kNr, nc - j0);
    float* dst = pb + j0 * kc;
    if (csb == 1) {
      const __mmask16 m0 = lanes(nr), m1 = lanes(nr - 16);
      for (int64_t p = 0; p < kc; ++p) {
        const float* src = b + p * rsb + j0;
        _mm512_store_ps(dst + p * kNr, _mm512_maskz_loadu_ps(m0, src));
        _mm512_store_ps(dst + p * kNr + 16, _mm512_maskz_loadu_ps(m1, src + 16));
      }
    } else if (rsb == 1) {
      // B is a transpose (each column contiguous, as W^T of a row-major weight): 16 x 16 blocks
      // transposed in registers.
      for (int64_t h = 0; h < kNr; h += 16) {
        const float* src = b + (j0 + h) * csb;
        const int64_t rows = nr - h;  // valid columns of B in this half (may be <= 0)
        int64_t p = 0;
        for (; p < kc; p += 16) {
          const __mmask16 mp = lanes(kc - p);
          __m512 r[16];
#pragma GCC unroll 16
          for (int j = 0; j < 16; ++j) r[j] = j < rows ? _mm512_maskz_loadu_ps(mp, src + j * csb + p) : _mm512_setzero_ps();
          transpose16(r);
          const int64_t n = min64(16, kc - p);
          for (int64_t q = 0; q < n; ++q) _mm512_store_ps(dst + (p + q) * kNr + h, r[q]);
        }
      }
    } else {
      for (int64_t j = 0; j < nr; ++j) {
        const float* src = b + (j0 + j) * csb;
        for (int64_t p = 0; p < kc; ++p) dst[p * kNr + j] = src[p * rsb];
      }
      for (int64_t j = nr; j < kNr; ++j)
        for (int64_t p = 0; p < kc; ++p) dst[p * kNr + j] = 0.f;
    }
  }
}

// C[0..mr) x [0..nr) (+)= sliver * panel over kc.
void tile(int64_t kc, const float* __restrict pa, const float* __restrict pb, float* c, int64_t ldc, int64_t mr,
          int64_t nr, bool acc) {
  __m512 c0[kMr], c1[kMr];
#pragma GCC unroll 12
  for (int i = 0; i < kMr; ++i) c0[i] = c1[i] = _mm512_setzero_ps();
  for (int64_t p = 0; p < kc; ++p) {
    const __m512 b0 = _mm512_load_ps(pb), b1 = _mm512_load_ps(pb + 16);
#pragma GCC unroll 12
    for (int i = 0; i < kMr; ++i) {
      const __m512 av = _mm512_set1_ps(pa[i]);
      c0[i] = _mm512_fmadd_ps(av, b0, c0[i]);
      c1[i] = _mm512_fmadd_ps(av, b1, c1[i]);
    }
    pa += kMr;
    pb += kNr;
  }
  const __mmask16 m0 = lanes(nr), m1 = lanes(nr - 16);
#pragma GCC unroll 12
  for (int i = 0; i < kMr; ++i) {
    if (i >= mr) break;
    float* row = c + i * ldc;
    __m512 v0 = c0[i], v1 = c1[i];
    if (acc) {
      v0 = _mm512_add_ps(v0, _mm512_maskz_loadu_ps(m0, row));
      v1 = _mm512_add_ps(v1, _mm512_maskz_loadu_ps(m1, row + 16));
    }
    _mm512_mask_storeu_ps(row, m0, v0);
    _mm512_mask_storeu_ps(row + 16, m1, v1);
  }
}

}  // namespace

namespace {

// The loops over blocks; pb_block(pc, kc, jc, nc) returns the packed B block of rows pc.. and
// columns jc.. (packing it into the scratch, or pointing into a B packed beforehand).
template <class PackedBlock>
void run(const GemmArgs& g, float* pa, PackedBlock pb_block) {
  if (g.M <= 0 || g.N <= 0) return;
  if (g.K <= 0) {
    if (!g.accumulate)
      for (int64_t i = 0; i < g.M; ++i)
        for (int64_t j = 0; j < g.N; ++j) g.c[i * g.ldc + j] = 0.f;
    return;
  }
  for (int64_t pc = 0; pc < g.K; pc += kKc) {
    const int64_t kc = min64(kKc, g.K - pc);
    const bool acc = g.accumulate || pc > 0;
    for (int64_t jc = 0; jc < g.N; jc += kNc) {
      const int64_t nc = min64(kNc, g.N - jc);
      const float* pb = pb_block(pc, kc, jc, nc);
      for (int64_t ic = 0; ic < g.M; ic += kMc) {
        const int64_t mc = min64(kMc, g.M - ic);
        pack_a(mc, kc, g.a + ic * g.rsa + pc * g.csa, g.rsa, g.csa, pa);
        for (int64_t jr = 0; jr < nc; jr += kNr)
          for (int64_t ir = 0; ir < mc; ir += kMr)
            tile(kc, pa + ir * kc, pb + jr * kc, g.c + (ic + ir) * g.ldc + jc + jr, g.ldc, min64(kMr, mc - ir),
                 min64(kNr, nc - jr), acc);
      }
    }
  }
}

inline int64_t padded_n(int64_t N) { return (N + kNr - 1) / kNr * kNr; }

}  // namespace

void sgemm_avx512(const GemmArgs& g, float* pa, float* pb) {
  run(g, pa, [&](int64_t pc, int64_t kc, int64_t jc, int64_t nc) {
    pack_b(kc, nc, g.b + pc * g.rsb + jc * g.csb, g.rsb, g.csb, pb);
    return static_cast<const float*>(pb);
  });
}

// Whole-B layout: the block of rows pc.. (kc of them) starts at pc * padded_n(N); within it, panel
// q (columns 32 q..) at q * 32 * kc, as pack_b lays out one block.
int64_t packed_b_floats(int64_t K, int64_t N) { return K * padded_n(N); }

void pack_b_avx512(int64_t K, int64_t N, const float* b, int64_t rsb, int64_t csb, float* out) {
  for (int64_t pc = 0; pc < K; pc += kKc)
    pack_b(min64(kKc, K - pc), N, b + pc * rsb, rsb, csb, out + pc * padded_n(N));
}

void sgemm_avx512_packed_b(const GemmArgs& g, const float* packed_b, float* pa) {
  const int64_t np = padded_n(g.N);
  run(g, pa, [&](int64_t pc, int64_t kc, int64_t jc, int64_t) { return packed_b + pc * np + jc * kc; });
}

}  // namespace insightmap::model::kernels
