// Private to the model libraries: linear weights packed once for the matrix kernel.
//
// y = x W^T for a weight W [out, in] reads W^T, which the kernel needs in its own panel layout;
// packing it on every product cost as much as the product itself for the decoder's short sequences.
// PackedWeights keeps the packed W^T of a set of weights and packs them again only when the store
// they come from changes (ParamStore::version()), so serving packs once and training once per
// optimiser step.
//
// On request it also keeps a bfloat16 copy of each W (as stored, [out, in]) for decoding: a decoded
// token reads every weight once, is bound by memory bandwidth, and reads half the bytes from the copy.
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
  // Makes the packed W^T of every id current for `ps`, and bfloat16 copies of the ids in `bf16_ids`
  // (a subset of ids), packing them over the OpenMP threads when `ps`, `ids` or `bf16_ids` changed
  // since the last call. Safe to call from several threads.
  void refresh(const ParamStore& ps, const std::vector<ParamId>& ids, const std::vector<ParamId>& bf16_ids);
  // The packed W^T of id, or null where it was not packed (the kernel path is off).
  const kernels::PackedB* find(ParamId id) const;
  // The bfloat16 copy of W of id (row-major [out, in], rounded to nearest even), or null.
  const uint16_t* find_bf16(ParamId id) const;
  // How many times the weights were packed (a cache that never hits shows here).
  int64_t packs() const { return packs_; }

 private:
  struct Entry {
    kernels::PackedB panels;
    std::vector<uint16_t> bf16;
  };
  std::mutex mu_;
  uint64_t version_ = 0;
  int64_t packs_ = 0;
  std::vector<ParamId> ids_, bf16_ids_;
  std::unordered_map<ParamId, Entry> packed_;
};

// y = x W^T + b (b may be null) with W = ps.mat(w): with `bf16`, through its bfloat16 copy where
// `packs` has one; otherwise through its packed form where `packs` has one and x has at least
// kernels::kMinKernelRows rows, else directly.
void linear_forward(MatRef y, const CMatRef& x, const ParamStore& ps, ParamId w, const float* b,
                    const PackedWeights* packs, bool bf16 = false);

}  // namespace insightmap::model::detail
