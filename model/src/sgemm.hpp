// Private to the model libraries: the single-precision matrix product every model kernel uses.
//
// sgemm(GemmArgs) computes C = op(A) op(B) (or C +=) for any strides (sgemm_kernel.hpp). Where
// use_avx512() it runs the project's own packed kernel (sgemm_avx512.cpp: 12 x 32 register tile);
// elsewhere, and for products of fewer than kMinKernelRows rows (decoding one token is a
// matrix-vector product), it calls OpenBLAS.
// Serial: callers split large products over threads (vision_gemm.hpp).
#pragma once

#include "sgemm_kernel.hpp"

#include <cstdlib>
#include <memory>

namespace insightmap::model::kernels {

inline constexpr int64_t kMinKernelRows = 4;

// True where the CPU has AVX-512 F/BW/VL/DQ and FMA (checked once) and the environment does not set
// INSIGHTMAP_KERNELS=portable (for comparisons; any value but auto/portable is an error). Every
// *_avx512 function runs only where this holds.
bool use_avx512();

void sgemm(const GemmArgs& g);

// "avx512" or "blas": the path of products with at least kMinKernelRows rows.
const char* sgemm_path();

// A right-hand operand B (K x N, e.g. W^T of a weight) packed once for the kernel, for a weight that
// many products use unchanged. Empty (nothing stored) where the kernel path is off.
class PackedB {
 public:
  PackedB() = default;
  PackedB(int64_t K, int64_t N, const float* b, int64_t rsb, int64_t csb);
  // Packs a B of the same shape into the storage already held (no allocation).
  void repack(const float* b, int64_t rsb, int64_t csb);
  bool empty() const { return !data_; }
  int64_t rows() const { return K_; }
  int64_t cols() const { return N_; }
  const float* data() const { return data_.get(); }

 private:
  struct Free {
    void operator()(float* p) const { std::free(p); }
  };
  int64_t K_ = 0, N_ = 0;
  std::unique_ptr<float, Free> data_;
};

// sgemm(g) with B taken from `packed` where the kernel runs; g.b and its strides must still
// describe the same B (the OpenBLAS path reads them).
void sgemm(const GemmArgs& g, const PackedB& packed);

}  // namespace insightmap::model::kernels
