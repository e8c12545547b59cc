#include "insightmap/model/param_store.hpp"

#include <malloc.h>

#include <algorithm>
#include <cstdlib>
#include <stdexcept>

extern "C" void openblas_set_num_threads(int num_threads);

namespace insightmap::model {

namespace {
// Eigen hands its large products to OpenBLAS (EIGEN_USE_BLAS, cmake/InsightMap.cmake). Our kernels
// parallelise with OpenMP around those products, so OpenBLAS's own pthreads would oversubscribe the
// cores; it runs single-threaded unless the user sets OPENBLAS_NUM_THREADS. Every model binary
// links this file (all parameters live in a ParamStore), so the setting is made before any product.
struct SerialBlas {
  SerialBlas() {
    if (!std::getenv("OPENBLAS_NUM_THREADS")) openblas_set_num_threads(1);
  }
} serial_blas;

// glibc serves blocks of 128 KiB and more with mmap and unmaps them on free (its adaptive threshold
// only follows the largest block freed so far), so every activation matrix of a forward pass is
// page-faulted in afresh: 23 % of a VAE encode was the kernel zeroing pages (perf). Blocks up to
// 32 MiB (glibc's maximum threshold) stay in the heap for reuse, and the heap is trimmed only when
// 1 GiB lies free at its top. insightmap-bench-vae, 64x64, 1 thread, idle: encode 16.8 -> 6.8 ms,
// decode 28.2 -> 12.7 ms, VAE train step 116 -> 59 ms. glibc's own MALLOC_MMAP_THRESHOLD_ /
// MALLOC_TRIM_THRESHOLD_ in the environment win.
struct RetainFreedMemory {
  RetainFreedMemory() {
    if (!std::getenv("MALLOC_MMAP_THRESHOLD_")) mallopt(M_MMAP_THRESHOLD, 32 << 20);
    if (!std::getenv("MALLOC_TRIM_THRESHOLD_")) mallopt(M_TRIM_THRESHOLD, 1 << 30);
  }
} retain_freed_memory;
}  // namespace

ParamId ParamStore::declare(const std::string& name, const Shape& shape, bool trainable) {
  if (finalized_) throw std::logic_error("ParamStore: declare('" + name + "') after finalize()");
  if (by_name_.count(name)) throw std::logic_error("ParamStore: parameter '" + name + "' declared twice");
  if (shape.empty() || numel(shape) <= 0)
    throw std::invalid_argument("ParamStore: parameter '" + name + "' has empty shape " + shape_str(shape));
  ParamInfo p;
  p.name = name;
  p.shape = shape;
  p.size = static_cast<size_t>(numel(shape));
  // Keep every parameter 16-float aligned so vectorised kernels can stream each one.
  p.offset = (total_ + 15) / 16 * 16;
  p.trainable = trainable;
  total_ = p.offset + p.size;
  params_.push_back(p);
  by_name_[name] = static_cast<ParamId>(params_.size() - 1);
  return static_cast<ParamId>(params_.size() - 1);
}

void ParamStore::finalize() {
  if (finalized_) throw std::logic_error("ParamStore: finalize() called twice");
  values_.assign(total_, 0.f);
  grads_.assign(total_, 0.f);
  finalized_ = true;
  touch();
}

void ParamStore::check(ParamId id) const {
  if (!finalized_) throw std::logic_error("ParamStore: access before finalize()");
  if (id < 0 || id >= size()) throw std::out_of_range("ParamStore: no parameter with id " + std::to_string(id));
}

ParamId ParamStore::find(const std::string& name) const {
  auto it = by_name_.find(name);
  return it == by_name_.end() ? -1 : it->second;
}

ParamId ParamStore::at(const std::string& name) const {
  auto id = find(name);
  if (id < 0) throw std::out_of_range("ParamStore: no parameter named '" + name + "'");
  return id;
}

namespace {
uint64_t fresh_version() {
  static std::atomic<uint64_t> next{0};
  return next.fetch_add(1, std::memory_order_relaxed) + 1;
}
}  // namespace

ParamStore::ParamStore() : version_(fresh_version()) {}
ParamStore::ParamStore(const ParamStore& o)
    : params_(o.params_), by_name_(o.by_name_), values_(o.values_), grads_(o.grads_), total_(o.total_),
      finalized_(o.finalized_), version_(fresh_version()) {}
ParamStore& ParamStore::operator=(const ParamStore& o) {
  if (this != &o) {
    params_ = o.params_;
    by_name_ = o.by_name_;
    values_ = o.values_;
    grads_ = o.grads_;
    total_ = o.total_;
    finalized_ = o.finalized_;
    touch();
  }
  return *this;
}
ParamStore::ParamStore(ParamStore&& o) noexcept
    : params_(std::move(o.params_)), by_name_(std::move(o.by_name_)), values_(std::move(o.values_)),
      grads_(std::move(o.grads_)), total_(o.total_), finalized_(o.finalized_), version_(fresh_version()) {
  o.touch();
}
ParamStore& ParamStore::operator=(ParamStore&& o) noexcept {
  if (this != &o) {
    params_ = std::move(o.params_);
    by_name_ = std::move(o.by_name_);
    values_ = std::move(o.values_);
    grads_ = std::move(o.grads_);
    total_ = o.total_;
    finalized_ = o.finalized_;
    touch();
    o.touch();
  }
  return *this;
}
void ParamStore::touch() { version_.store(fresh_version(), std::memory_order_relaxed); }

float* ParamStore::value(ParamId id) {
  check(id);
  touch();
  return values_.data() + params_[id].offset;
}
const float* ParamStore::value(ParamId id) const { check(id); return values_.data() + params_[id].offset; }
float* ParamStore::grad(ParamId id) { check(id); return grads_.data() + params_[id].offset; }
const float* ParamStore::grad(ParamId id) const { check(id); return grads_.data() + params_[id].offset; }

namespace {
std::pair<Eigen::Index, Eigen::Index> rows_cols(const ParamInfo& p) {
  if (p.shape.size() == 1) return {1, p.shape[0]};
  const Eigen::Index rows = p.shape[0];
  return {rows, static_cast<Eigen::Index>(p.size) / rows};  // [out, in, kh, kw] -> [out, in*kh*kw]
}
}  // namespace

MatMap ParamStore::mat(ParamId id) {
  auto [r, c] = rows_cols(info(id));
  return MatMap(value(id), r, c);
}
ConstMatMap ParamStore::mat(ParamId id) const {
  auto [r, c] = rows_cols(info(id));
  return ConstMatMap(value(id), r, c);
}
MatMap ParamStore::grad_mat(ParamId id) {
  auto [r, c] = rows_cols(info(id));
  return MatMap(grad(id), r, c);
}
VecMap ParamStore::vec(ParamId id) { return VecMap(value(id), static_cast<Eigen::Index>(info(id).size)); }
ConstVecMap ParamStore::vec(ParamId id) const {
  return ConstVecMap(value(id), static_cast<Eigen::Index>(info(id).size));
}
VecMap ParamStore::grad_vec(ParamId id) { return VecMap(grad(id), static_cast<Eigen::Index>(info(id).size)); }

void ParamStore::zero_grad() {
  // Tens of MB for a real model: spread over the OpenMP threads in page-sized multiples.
  constexpr size_t kChunk = size_t{1} << 16;
  const long chunks = static_cast<long>((grads_.size() + kChunk - 1) / kChunk);
  float* g = grads_.data();
  const size_t n = grads_.size();
#pragma omp parallel for schedule(static) if (chunks > 8)
  for (long c = 0; c < chunks; ++c) {
    const size_t b = static_cast<size_t>(c) * kChunk;
    std::fill(g + b, g + std::min(n, b + kChunk), 0.f);
  }
}

int ParamStore::load(const SafetensorsFile& file, bool strict, const std::string& prefix) {
  if (!finalized_) throw std::logic_error("ParamStore: load() before finalize()");
  touch();
  int loaded = 0;
  for (ParamId id = 0; id < size(); ++id) {
    const auto& p = params_[id];
    const std::string name = prefix + p.name;
    if (!file.has(name)) {
      if (strict) throw SafetensorsError("checkpoint '" + file.path() + "' lacks parameter '" + name + "'");
      continue;
    }
    file.read_f32(name, value(id), p.shape);  // throws naming both shapes on a mismatch
    ++loaded;
  }
  return loaded;
}

void ParamStore::save(const std::string& path, const std::string& only_prefix,
                      const std::map<std::string, std::string>& metadata) const {
  std::vector<NamedTensor> out;
  for (ParamId id = 0; id < size(); ++id) {
    const auto& p = params_[id];
    if (p.name.rfind(only_prefix, 0) != 0) continue;
    NamedTensor t;
    t.name = p.name;
    t.shape = p.shape;
    t.f32.assign(value(id), value(id) + p.size);
    out.push_back(std::move(t));
  }
  write_safetensors(path, out, metadata);
}

std::vector<NamedTensor> ParamStore::grads_named() const {
  std::vector<NamedTensor> out;
  for (ParamId id = 0; id < size(); ++id) {
    const auto& p = params_[id];
    if (!p.trainable) continue;
    NamedTensor t;
    t.name = p.name;
    t.shape = p.shape;
    t.f32.assign(grad(id), grad(id) + p.size);
    out.push_back(std::move(t));
  }
  return out;
}

}  // namespace insightmap::model
