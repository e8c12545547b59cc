// Private to the TSDF sources: block storage, voxel addressing and the thread helper shared by
// integration (tsdf.cpp) and surface extraction (tsdf_mesh.cpp).
#pragma once

#include "insightmap/foundation/parallel.hpp"
#include "insightmap/spatial/tsdf.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <unordered_map>
#include <vector>

namespace insightmap::spatial::detail {

// Block coordinates packed into 21 bits each (±1M blocks = ±400 km at 5 cm voxels).
constexpr std::int32_t kKeyBias = 1 << 20;
inline std::uint64_t pack_block(const Eigen::Vector3i& b) {
  return (static_cast<std::uint64_t>(b.x() + kKeyBias) << 42) |
         (static_cast<std::uint64_t>(b.y() + kKeyBias) << 21) |
         static_cast<std::uint64_t>(b.z() + kKeyBias);
}
inline bool block_in_range(const Eigen::Vector3i& b) {
  return (b.array().abs() < kKeyBias - 1).all();
}

struct KeyHash {
  std::size_t operator()(std::uint64_t k) const noexcept {
    // splitmix64 finaliser: packed keys differ in few high bits, std::hash<uint64_t> is identity.
    k ^= k >> 30;
    k *= 0xbf58476d1ce4e5b9ULL;
    k ^= k >> 27;
    k *= 0x94d049bb133111ebULL;
    k ^= k >> 31;
    return static_cast<std::size_t>(k);
  }
};

inline int local_index(int x, int y, int z) { return x + kBlockSide * (y + kBlockSide * z); }

// Floor division by kBlockSide that is right for negative voxel coordinates too
// (>> on a negative int is an arithmetic shift in C++20, i.e. floor).
inline Eigen::Vector3i block_of_voxel(const Eigen::Vector3i& g) {
  return Eigen::Vector3i(g.x() >> 3, g.y() >> 3, g.z() >> 3);
}
static_assert(kBlockSide == 8, "block_of_voxel assumes 8 voxels per block side");

struct BlockStore {
  std::unordered_map<std::uint64_t, std::int32_t, KeyHash> index;
  std::vector<Eigen::Vector3i> coords;               // block coordinates, allocation order
  std::vector<std::unique_ptr<Voxel[]>> voxels;      // kBlockVoxels each

  const Voxel* find_block(const Eigen::Vector3i& b) const {
    auto it = index.find(pack_block(b));
    return it == index.end() ? nullptr : voxels[static_cast<std::size_t>(it->second)].get();
  }
};

// Voxel lookup by global voxel coordinates with a one-block cache: neighbour queries from one
// block mostly stay inside it.
class VoxelLookup {
 public:
  explicit VoxelLookup(const BlockStore& store) : store_(store) {}
  const Voxel* get(const Eigen::Vector3i& g) {
    const Eigen::Vector3i b = block_of_voxel(g);
    if (!cached_valid_ || b != cached_coord_) {
      cached_ = store_.find_block(b);
      cached_coord_ = b;
      cached_valid_ = true;
    }
    if (cached_ == nullptr) return nullptr;
    const Eigen::Vector3i l = g - b * kBlockSide;
    return &cached_[local_index(l.x(), l.y(), l.z())];
  }
  // Observed voxel or nullptr.
  const Voxel* observed(const Eigen::Vector3i& g) {
    const Voxel* v = get(g);
    return (v != nullptr && v->weight > 0.0f) ? v : nullptr;
  }

 private:
  const BlockStore& store_;
  const Voxel* cached_ = nullptr;
  Eigen::Vector3i cached_coord_ = Eigen::Vector3i::Zero();
  bool cached_valid_ = false;
};

using foundation::resolve_threads;

// Runs f(begin, end, chunk) over [0, n) cut into at most `threads` contiguous chunks of >= 64 items
// (foundation::parallel_chunks: deterministic chunks, a worker's exception reaches the caller).
template <class F>
void parallel_chunks(int threads, std::size_t n, F&& f) {
  foundation::parallel_chunks(threads, n, 64, f);
}

// Calls cb(point_world, rgb, voxel_a, voxel_b, axis) for every zero crossing between an observed
// voxel of block `bi` and its observed +x/+y/+z neighbour, skipping values near the truncation
// limit (they are clamped, not distances; Open3D uses the same 0.98 cut).
template <class Cb>
void for_each_crossing(const BlockStore& store, std::size_t bi, float voxel, float trunc,
                       VoxelLookup& lookup, Cb&& cb) {
  const float limit = 0.98f * trunc;
  const Voxel* blk = store.voxels[bi].get();
  const Eigen::Vector3i base = store.coords[bi] * kBlockSide;
  for (int z = 0; z < kBlockSide; ++z) {
    for (int y = 0; y < kBlockSide; ++y) {
      for (int x = 0; x < kBlockSide; ++x) {
        const Voxel& v0 = blk[local_index(x, y, z)];
        if (v0.weight <= 0.0f || std::fabs(v0.sdf) >= limit) continue;
        const Eigen::Vector3i g = base + Eigen::Vector3i(x, y, z);
        for (int axis = 0; axis < 3; ++axis) {
          Eigen::Vector3i gn = g;
          gn[axis] += 1;
          const int l = axis == 0 ? x : (axis == 1 ? y : z);
          const Voxel* v1 = (l + 1 < kBlockSide)
                                ? &blk[local_index(gn.x() - base.x(), gn.y() - base.y(),
                                                   gn.z() - base.z())]
                                : lookup.get(gn);
          if (v1 == nullptr || v1->weight <= 0.0f || std::fabs(v1->sdf) >= limit) continue;
          if ((v0.sdf < 0.0f) == (v1->sdf < 0.0f)) continue;
          // Guarded: the signs differ, so v0.sdf - v1->sdf is non-zero.
          const float t = v0.sdf / (v0.sdf - v1->sdf);
          Eigen::Vector3f p = (g.cast<float>() + Eigen::Vector3f::Constant(0.5f)) * voxel;
          p[axis] += t * voxel;
          std::array<std::uint8_t, 3> rgb;
          for (int c = 0; c < 3; ++c) {
            rgb[static_cast<std::size_t>(c)] = static_cast<std::uint8_t>(std::lround(
                (1.0f - t) * v0.rgb[static_cast<std::size_t>(c)] +
                t * v1->rgb[static_cast<std::size_t>(c)]));
          }
          cb(p, rgb, g, axis, t);
        }
      }
    }
  }
}

}  // namespace insightmap::spatial::detail
