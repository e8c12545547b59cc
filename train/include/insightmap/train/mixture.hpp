#pragma once
// The mixture sampler: an infinite, deterministic stream of training items drawn from per-task
// pools with the configured weights (paper: 65 % navigation). Position p of the stream depends
// only on (seed, p, the pools): the task at p is drawn from an RNG seeded by (seed, p); the k-th
// draw of a task takes pool[perm_e[k mod n]] with perm_e the pool's shuffle for epoch e = k / n.
// So the state that --resume needs is just (position, per-task draw counts), and it is saved in
// every checkpoint.

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace insightmap::train {

// An item: (source, index) — source 0 is the corpus, 1 the DAgger aggregate.
struct ItemRef {
  int source = 0;
  std::size_t index = 0;
  bool operator==(const ItemRef&) const = default;
};

struct StreamState {
  std::uint64_t position = 0;
  std::map<std::string, std::uint64_t> taken;  // per task: draws so far
  bool operator==(const StreamState&) const = default;
};

class MixtureStream {
 public:
  // Tasks with weight 0 or an empty pool are never drawn; throws std::invalid_argument if no task
  // can be drawn (naming the weights and pool sizes).
  MixtureStream(std::map<std::string, std::vector<ItemRef>> pools, std::map<std::string, double> weights,
                std::uint64_t seed);
  // The item at the current position and its task, without advancing.
  ItemRef peek(std::string* task = nullptr) const;
  void advance();
  const StreamState& state() const { return state_; }
  void set_state(const StreamState& s) { state_ = s; }
  const std::map<std::string, std::vector<ItemRef>>& pools() const { return pools_; }

 private:
  std::string task_at(std::uint64_t position) const;
  std::map<std::string, std::vector<ItemRef>> pools_;
  std::vector<std::string> tasks_;
  std::vector<double> cumulative_;
  std::uint64_t seed_;
  StreamState state_;
  // cache of the current epoch's permutation per task
  mutable std::map<std::string, std::pair<std::uint64_t, std::vector<std::size_t>>> perms_;
};

// Adds `states` DAgger items (source 1) to the navigation draws. share < 0: into pools["nav"],
// each as likely as a corpus example; share in [0, 1]: as their own pool "dagger" that takes that
// share of the navigation weight (weights["nav"] is scaled by 1 - share).
void add_dagger_pool(std::map<std::string, std::vector<ItemRef>>& pools, std::map<std::string, double>& weights,
                     std::size_t states, double share);

// 64-bit mix of two values (splitmix64 finaliser): the seeds of every derived RNG.
std::uint64_t mix_seed(std::uint64_t a, std::uint64_t b);

}  // namespace insightmap::train
