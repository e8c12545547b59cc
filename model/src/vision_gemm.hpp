// Private to the model libraries: the one threaded matrix-product helper, used by every vision
// kernel and by the decoder's linear backward (ops.cpp).
//
// Why not let Eigen thread its own GEMMs: Eigen's OpenMP GEMM splits one product across threads
// that synchronise by spinning on shared packed blocks; on a loaded machine (more runnable threads
// than cores) a spinning thread waits a whole scheduler slice for a descheduled peer, and a VAE
// step made of hundreds of small products became ~100x slower than single-threaded. Here each
// thread computes an independent slice of the output with a serial GEMM (Eigen runs serially
// inside a parallel region), so the only synchronisation is the region's closing barrier.
#pragma once

#include <Eigen/Core>
#include <omp.h>

#include <algorithm>

namespace insightmap::model::vision::detail {

// Multiply-adds per thread below which a product stays on one thread (~0.2 ms of work): a
// parallel region costs far less than that on an idle machine and not much more on a loaded one.
inline constexpr double kMinGemmWorkPerThread = 2e6;

// Keeps Eigen single-threaded for one product. Eigen asks omp_get_max_threads() on every product,
// and omp_set_num_threads changes only the calling thread's setting, so this touches no other thread.
struct SerialEigenScope {
  int saved = omp_get_max_threads();
  SerialEigenScope() { omp_set_num_threads(1); }
  ~SerialEigenScope() { omp_set_num_threads(saved); }
  SerialEigenScope(const SerialEigenScope&) = delete;
  SerialEigenScope& operator=(const SerialEigenScope&) = delete;
};

// out = a * b (accumulate = false) or out += a * b. a, b, out: Eigen expressions/maps of matching shapes.
template <class Out, class A, class B>
void gemm(Out&& out, const A& a, const B& b, bool accumulate) {
  const double work = static_cast<double>(out.rows()) * static_cast<double>(out.cols()) * static_cast<double>(a.cols());
  const int nt = omp_in_parallel() ? 1
                                   : std::min<int>(omp_get_max_threads(), static_cast<int>(work / kMinGemmWorkPerThread));
  if (nt <= 1) {
    const SerialEigenScope serial;
    if (accumulate)
      out.noalias() += a * b;
    else
      out.noalias() = a * b;
    return;
  }
  const bool by_cols = out.cols() >= out.rows();
#pragma omp parallel num_threads(nt)
  {
    const int t = omp_get_thread_num(), n = omp_get_num_threads();
    const Eigen::Index len = by_cols ? out.cols() : out.rows();
    const Eigen::Index s0 = len * t / n, s1 = len * (t + 1) / n;
    if (s1 > s0) {
      if (by_cols) {
        auto o = out.middleCols(s0, s1 - s0);
        if (accumulate)
          o.noalias() += a * b.middleCols(s0, s1 - s0);
        else
          o.noalias() = a * b.middleCols(s0, s1 - s0);
      } else {
        auto o = out.middleRows(s0, s1 - s0);
        if (accumulate)
          o.noalias() += a.middleRows(s0, s1 - s0) * b;
        else
          o.noalias() = a.middleRows(s0, s1 - s0) * b;
      }
    }
  }
}

}  // namespace insightmap::model::vision::detail
