#include "packed_weights.hpp"


#include <omp.h>

namespace insightmap::model::detail {

void PackedWeights::refresh(const ParamStore& ps, const std::vector<ParamId>& ids) {
  const std::lock_guard<std::mutex> lock(mu_);
  if (ps.version() == version_ && packed_.size() == ids.size()) return;
  if (packed_.size() != ids.size()) {  // first use: allocate (and pack) every weight
    std::vector<kernels::PackedB> out(ids.size());
#pragma omp parallel for schedule(dynamic) if (ids.size() > 1 && !omp_in_parallel())
    for (size_t i = 0; i < ids.size(); ++i) {
      const ConstMatMap W = ps.mat(ids[i]);
      // B = W^T: element (p, j) = W(j, p)
      out[i] = kernels::PackedB(W.cols(), W.rows(), W.data(), 1, W.cols());
    }
    packed_.clear();
    for (size_t i = 0; i < ids.size(); ++i) packed_.emplace(ids[i], std::move(out[i]));
  } else {  // the same weights with new values: pack into the storage held
#pragma omp parallel for schedule(dynamic) if (ids.size() > 1 && !omp_in_parallel())
    for (size_t i = 0; i < ids.size(); ++i) {
      const ConstMatMap W = ps.mat(ids[i]);
      packed_.at(ids[i]).repack(W.data(), 1, W.cols());
    }
  }
  version_ = ps.version();
  ++packs_;
}

const kernels::PackedB* PackedWeights::find(ParamId id) const {
  const auto it = packed_.find(id);
  return it == packed_.end() || it->second.empty() ? nullptr : &it->second;
}

void linear_forward(MatRef y, const CMatRef& x, const ParamStore& ps, ParamId w, const float* b,
                    const PackedWeights* packs) {
  const kernels::PackedB* pw = packs ? packs->find(w) : nullptr;
  if (!pw || x.rows() < kernels::kMinKernelRows) {  // the packed form is for the matrix kernel only
    ops::linear_forward(y, x, ps.mat(w), b);
    return;
  }
  const ConstMatMap W = ps.mat(w);
  if (x.cols() != W.cols() || y.rows() != x.rows() || y.cols() != W.rows())
    throw std::invalid_argument("linear_forward: x is " + std::to_string(x.rows()) + "x" + std::to_string(x.cols()) +
                                ", W is " + std::to_string(W.rows()) + "x" + std::to_string(W.cols()) + ", y is " +
                                std::to_string(y.rows()) + "x" + std::to_string(y.cols()));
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
