// Private to the model libraries: the one threaded matrix-product helper, used by every vision
// kernel and by the decoder (ops.cpp). The product itself is kernels::sgemm (sgemm.hpp).
//
// Why not let Eigen thread its own GEMMs: Eigen's OpenMP GEMM splits one product across threads
// that synchronise by spinning on shared packed blocks; on a loaded machine (more runnable threads
// than cores) a spinning thread waits a whole scheduler slice for a descheduled peer, and a VAE
// step made of hundreds of small products became ~100x slower than single-threaded. Here each
// thread computes an independent slice of the output with a serial GEMM, so the only
// synchronisation is the region's closing barrier.
#pragma once

#include <omp.h>
#include <Eigen/Core>

#include "sgemm.hpp"

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace insightmap::model::vision::detail {

// Multiply-adds per thread below which a product stays on one thread (~0.2 ms of work): a
// parallel region costs far less than that on an idle machine and not much more on a loaded one.
inline constexpr double kMinGemmWorkPerThread = 2e6;
// Bytes of the matrix operand per thread below which a product of fewer than kMinKernelRows rows
// stays on one thread (~10 us of streaming from cache).
inline constexpr double kMinVectorBytesPerThread = 128 * 1024;

// Row and column strides (in elements) of an Eigen expression with direct access: a Matrix,
// Map, Ref, Block or Transpose of one of them.
template <class X>
int64_t row_stride(const X& x) {
  return X::IsRowMajor ? x.outerStride() : x.innerStride();
}
template <class X>
int64_t col_stride(const X& x) {
  return X::IsRowMajor ? x.innerStride() : x.outerStride();
}

// out = a * b (accumulate = false) or out += a * b, through kernels::sgemm (sgemm.hpp). a, b, out:
// direct-access Eigen expressions of matching shapes; out has unit column stride (row-major).
template <class Out, class A, class B>
void serial_gemm(Out&& out, const A& a, const B& b, bool accumulate) {
  kernels::GemmArgs g;
  g.M = out.rows();
  g.N = out.cols();
  g.K = a.cols();
  g.a = a.data();
  g.rsa = row_stride(a);
  g.csa = col_stride(a);
  g.b = b.data();
  g.rsb = row_stride(b);
  g.csb = col_stride(b);
  g.c = out.data();
  g.ldc = row_stride(out);
  g.accumulate = accumulate;
  if (a.rows() != g.M || b.cols() != g.N || b.rows() != g.K || (g.M > 1 && g.N > 1 && col_stride(out) != 1))
    throw std::invalid_argument("gemm: shapes (" + std::to_string(a.rows()) + "x" + std::to_string(a.cols()) + ") * (" +
                                std::to_string(b.rows()) + "x" + std::to_string(b.cols()) + ") -> (" +
                                std::to_string(g.M) + "x" + std::to_string(g.N) + ") or a non-row-major output");
  if (g.M == 1) g.ldc = g.N;
  kernels::sgemm(g);
}

// The same, split over the OpenMP threads by output slices when the product is large enough and
// the caller is not already inside a parallel region.
template <class Out, class A, class B>
void gemm(Out&& out, const A& a, const B& b, bool accumulate) {
  const double work = static_cast<double>(out.rows()) * static_cast<double>(out.cols()) * static_cast<double>(a.cols());
  // A product of a few rows (decoding) is bound by reading b, not by arithmetic: it is split
  // when b is large enough that each thread streams at least kMinVectorBytesPerThread of it.
  const double per_thread =
      out.rows() < kernels::kMinKernelRows
          ? static_cast<double>(b.rows()) * static_cast<double>(b.cols()) * sizeof(float) / kMinVectorBytesPerThread
          : work / kMinGemmWorkPerThread;
  const int nt = omp_in_parallel() ? 1 : std::min<int>(omp_get_max_threads(), static_cast<int>(per_thread));
  if (nt <= 1) {
    serial_gemm(out, a, b, accumulate);
    return;
  }
  // Slices are whole multiples of 32 columns (the kernel's panel width) where the output is split by columns.
  const bool by_cols = out.cols() >= out.rows();
  const Eigen::Index len = by_cols ? out.cols() : out.rows(), unit = by_cols ? 32 : 1;
  const Eigen::Index units = (len + unit - 1) / unit;
#pragma omp parallel num_threads(nt)
  {
    const int t = omp_get_thread_num(), n = omp_get_num_threads();
    const Eigen::Index s0 = std::min(len, units * t / n * unit), s1 = std::min(len, units * (t + 1) / n * unit);
    if (s1 > s0) {
      if (by_cols)
        serial_gemm(out.middleCols(s0, s1 - s0), a, b.middleCols(s0, s1 - s0), accumulate);
      else
        serial_gemm(out.middleRows(s0, s1 - s0), a.middleRows(s0, s1 - s0), b, accumulate);
    }
  }
}

}  // namespace insightmap::model::vision::detail
