// One arena per lifetime (house style): every parameter of a model is declared by name and shape
// during planning; finalize() then allocates one contiguous arena for values and one for gradients
// (and the optimiser keeps its moments in arenas of the same size), and hands out Eigen maps.
// A parameter is reached by the handle declare() returned; names are BAGEL's state_dict names.
#pragma once

#include "insightmap/model/safetensors.hpp"
#include "insightmap/model/tensor.hpp"

#include <atomic>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

namespace insightmap::model {

using ParamId = int;

struct ParamInfo {
  std::string name;
  Shape shape;
  size_t offset = 0;  // float offset into the arenas
  size_t size = 0;
  bool trainable = true;  // frozen parameters (sin-cos tables, a frozen VAE) get no gradient
};

class ParamStore {
 public:
  ParamStore();
  ParamStore(const ParamStore& o);
  ParamStore& operator=(const ParamStore& o);
  ParamStore(ParamStore&& o) noexcept;
  ParamStore& operator=(ParamStore&& o) noexcept;

  // Planning: declare before finalize(). Throws on a duplicate name or after finalize().
  ParamId declare(const std::string& name, const Shape& shape, bool trainable = true);
  // Allocates the arenas (values zero-initialised). Throws if called twice.
  void finalize();
  bool finalized() const { return finalized_; }

  int size() const { return static_cast<int>(params_.size()); }
  const ParamInfo& info(ParamId id) const { return params_.at(id); }
  ParamId find(const std::string& name) const;  // -1 if absent
  ParamId at(const std::string& name) const;    // throws naming the parameter
  size_t total_floats() const { return total_; }

  // Non-const access marks the values changed (version()). Write through the pointer before the
  // next forward that reads them, and fetch it again for a later write: the decoder keeps its
  // weights packed while the version stays the same.
  float* value(ParamId id);
  const float* value(ParamId id) const;
  float* grad(ParamId id);
  const float* grad(ParamId id) const;
  // 2-D parameters [rows, cols] (a 1-D parameter [n] is a 1 x n matrix).
  MatMap mat(ParamId id);
  ConstMatMap mat(ParamId id) const;
  MatMap grad_mat(ParamId id);
  VecMap vec(ParamId id);
  ConstVecMap vec(ParamId id) const;
  VecMap grad_vec(ParamId id);

  std::vector<float>& values() {
    touch();
    return values_;
  }
  const std::vector<float>& values() const { return values_; }
  std::vector<float>& grads() { return grads_; }
  const std::vector<float>& grads() const { return grads_; }
  void zero_grad();
  void set_trainable(ParamId id, bool trainable) { params_.at(id).trainable = trainable; }

  // Loads every declared parameter whose name `prefix + name` is in `file`. With strict = true a
  // missing tensor or any shape mismatch throws with the name and both shapes; tensors in the file
  // that were not declared are ignored (returned count says how many were loaded).
  int load(const SafetensorsFile& file, bool strict = true, const std::string& prefix = "");
  // Writes the parameters (optionally only those whose name starts with `only_prefix`) atomically.
  void save(const std::string& path, const std::string& only_prefix = "",
            const std::map<std::string, std::string>& metadata = {}) const;
  // Changes on every non-const access to the values (value, mat, vec, values, load) and differs
  // between stores (copies included), so anything derived from the values (the decoder's packed
  // weights) is current exactly while (store, version) is unchanged. Reads through a const store
  // leave it alone.
  uint64_t version() const { return version_.load(std::memory_order_relaxed); }

  // The gradients under the parameter names (for comparison with a reference dump).
  std::vector<NamedTensor> grads_named() const;

 private:
  void check(ParamId id) const;
  std::vector<ParamInfo> params_;
  std::unordered_map<std::string, ParamId> by_name_;
  std::vector<float> values_, grads_;
  size_t total_ = 0;
  bool finalized_ = false;
  std::atomic<uint64_t> version_;
  void touch();
};

}  // namespace insightmap::model
