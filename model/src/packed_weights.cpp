#include "packed_weights.hpp"

#include "vecmath_kernel.hpp"
#include "vision_gemm.hpp"

#include <omp.h>

#include <algorithm>
#include <cstring>

namespace insightmap::model::detail {
namespace {

// float32 -> bfloat16, rounded to nearest even (NaN stays a quiet NaN).
uint16_t to_bf16(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((u >> 16) | 0x40u);
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<uint16_t>(u >> 16);
}

float from_bf16(uint16_t h) {
  const uint32_t u = static_cast<uint32_t>(h) << 16;
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

void fill_bf16(std::vector<uint16_t>& out, const ConstMatMap& W, bool on) {
  if (!on) {
    std::vector<uint16_t>().swap(out);
    return;
  }
  out.resize(static_cast<size_t>(W.size()));
  const float* w = W.data();
  for (size_t i = 0; i < out.size(); ++i) out[i] = to_bf16(w[i]);
}

// y = x W^T (+ b) for the (few) rows of x, W [n, k] as bfloat16; split over the threads by output
// columns when each thread streams at least kMinVectorBytesPerThread of W.
void bf16_product(MatRef y, const CMatRef& x, const uint16_t* w, int64_t n, int64_t k, const float* b) {
  const int64_t m = x.rows();
  const auto part = [&](int64_t j0, int64_t j1) {
    if (kernels::use_avx512()) {
      kernels::gemv_bf16_avx512(y.data(), y.outerStride(), x.data(), x.outerStride(), m, w, k, j0, j1);
    } else {
      for (int64_t r = 0; r < m; ++r)
        for (int64_t j = j0; j < j1; ++j) {
          float s = 0;
          for (int64_t p = 0; p < k; ++p) s += x(r, p) * from_bf16(w[j * k + p]);
          y(r, j) = s;
        }
    }
    if (b)
      for (int64_t r = 0; r < m; ++r)
        for (int64_t j = j0; j < j1; ++j) y(r, j) += b[j];
  };
  const double per_thread = static_cast<double>(n) * static_cast<double>(k) * sizeof(uint16_t) /
                            vision::detail::kMinVectorBytesPerThread;
  const int nt = omp_in_parallel() ? 1 : std::min<int>(omp_get_max_threads(), static_cast<int>(per_thread));
  if (nt <= 1) {
    part(0, n);
    return;
  }
  const int64_t units = (n + 3) / 4;  // whole groups of 4 columns (the kernel's tile)
#pragma omp parallel num_threads(nt)
  {
    const int t = omp_get_thread_num(), nth = omp_get_num_threads();
    const int64_t j0 = std::min(n, units * t / nth * 4), j1 = std::min(n, units * (t + 1) / nth * 4);
    if (j1 > j0) part(j0, j1);
  }
}

}  // namespace

void PackedWeights::refresh(const ParamStore& ps, const std::vector<ParamId>& ids,
                            const std::vector<ParamId>& bf16_ids) {
  const std::lock_guard<std::mutex> lock(mu_);
  if (ps.version() == version_ && ids == ids_ && bf16_ids == bf16_ids_ && !packed_.empty()) return;
  const auto bf16 = [&](ParamId id) { return std::find(bf16_ids.begin(), bf16_ids.end(), id) != bf16_ids.end(); };
  if (ids != ids_ || packed_.empty()) {  // first use or another set: allocate (and pack) every weight
    std::vector<Entry> out(ids.size());
#pragma omp parallel for schedule(dynamic) if (ids.size() > 1 && !omp_in_parallel())
    for (size_t i = 0; i < ids.size(); ++i) {
      const ConstMatMap W = ps.mat(ids[i]);
      // B = W^T: element (p, j) = W(j, p)
      out[i].panels = kernels::PackedB(W.cols(), W.rows(), W.data(), 1, W.cols());
      fill_bf16(out[i].bf16, W, bf16(ids[i]));
    }
    packed_.clear();
    for (size_t i = 0; i < ids.size(); ++i) packed_.emplace(ids[i], std::move(out[i]));
    ids_ = ids;
  } else {  // the same weights with new values: pack into the storage held
#pragma omp parallel for schedule(dynamic) if (ids.size() > 1 && !omp_in_parallel())
    for (size_t i = 0; i < ids.size(); ++i) {
      const ConstMatMap W = ps.mat(ids[i]);
      Entry& e = packed_.at(ids[i]);
      e.panels.repack(W.data(), 1, W.cols());
      fill_bf16(e.bf16, W, bf16(ids[i]));
    }
  }
  version_ = ps.version();
  bf16_ids_ = bf16_ids;
  ++packs_;
}

const kernels::PackedB* PackedWeights::find(ParamId id) const {
  const auto it = packed_.find(id);
  return it == packed_.end() || it->second.panels.empty() ? nullptr : &it->second.panels;
}

const uint16_t* PackedWeights::find_bf16(ParamId id) const {
  const auto it = packed_.find(id);
  return it == packed_.end() || it->second.bf16.empty() ? nullptr : it->second.bf16.data();
}

void linear_forward(MatRef y, const CMatRef& x, const ParamStore& ps, ParamId w, const float* b,
                    const PackedWeights* packs, bool bf16) {
  const ConstMatMap W = ps.mat(w);
  if (x.cols() != W.cols() || y.rows() != x.rows() || y.cols() != W.rows())
    throw std::invalid_argument("linear_forward: x is " + std::to_string(x.rows()) + "x" + std::to_string(x.cols()) +
                                ", W is " + std::to_string(W.rows()) + "x" + std::to_string(W.cols()) + ", y is " +
                                std::to_string(y.rows()) + "x" + std::to_string(y.cols()));
  if (const uint16_t* h = bf16 && packs ? packs->find_bf16(w) : nullptr) {
    bf16_product(y, x, h, W.rows(), W.cols(), b);
    return;
  }
  const kernels::PackedB* pw = packs ? packs->find(w) : nullptr;
  if (!pw || x.rows() < kernels::kMinKernelRows) {  // the packed form is for the matrix kernel only
    ops::linear_forward(y, x, W, b);
    return;
  }
  kernels::GemmArgs g;
  g.M = x.rows();
  g.N = W.rows();
  g.K = W.cols();
  g.a = x.data();
  g.rsa = x.outerStride();
  g.csa = 1;
  g.b = W.data();
  g.rsb = 1;
  g.csb = W.cols();
  g.c = y.data();
  g.ldc = y.outerStride();
  kernels::sgemm(g, *pw);
  if (b) y.rowwise() += Eigen::Map<const RowVec>(b, W.rows());
}

}  // namespace insightmap::model::detail
