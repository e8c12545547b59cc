// Private to the model libraries: linear weights packed once for the matrix kernel.
//
// y = x W^T for a weight W [out, in] reads W^T, which the kernel needs in its own panel layout;
// packing it on every product cost as much as the product itself for the decoder's short sequences.
// PackedWeights keeps the packed W^T of a set of weights and packs them again only when the store
// they come from changes (ParamStore::version()), so serving packs once and training once per
// optimiser step.
#pragma once

#include "insightmap/model/ops.hpp"
#include "insightmap/model/param_store.hpp"
#include "sgemm.hpp"

#include <cstdint>
#include <mutex>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

namespace insightmap::model::detail {

class PackedWeights {
 public:
  // Makes the packed W^T of every id current for `ps` (packing them over the OpenMP threads when
  // `ps` changed since the last call). Safe to call from several threads.
  void refresh(const ParamStore& ps, const std::vector<ParamId>& ids);
  // The packed W^T of id, or null where it was not packed (the kernel path is off).
  const kernels::PackedB* find(ParamId id) const;
  // How many times the weights were packed (a cache that never hits shows here).
  int64_t packs() const { return packs_; }

 private:
  std::mutex mu_;
  uint64_t version_ = 0;
  int64_t packs_ = 0;
  std::unordered_map<ParamId, kernels::PackedB> packed_;
};

// y = x W^T + b (b may be null) with W = ps.mat(w), through its packed form where `packs` has one.
void linear_forward(MatRef y, const CMatRef& x, const ParamStore& ps, ParamId w, const float* b,
                    const PackedWeights* packs);

}  // namespace insightmap::model::detail
