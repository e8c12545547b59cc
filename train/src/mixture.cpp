#include "insightmap/train/mixture.hpp"

#include "insightmap/data/shard.hpp"

#include <random>
#include <sstream>
#include <stdexcept>

namespace insightmap::train {

std::uint64_t mix_seed(std::uint64_t a, std::uint64_t b) {
  std::uint64_t z = a + 0x9e3779b97f4a7c15ULL * (b + 1);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

namespace {
std::uint64_t name_hash(const std::string& s) {
  std::uint64_t h = 1469598103934665603ULL;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ULL;
  return h;
}
}  // namespace

MixtureStream::MixtureStream(std::map<std::string, std::vector<ItemRef>> pools, std::map<std::string, double> weights,
                             std::uint64_t seed)
    : pools_(std::move(pools)), seed_(seed) {
  double total = 0;
  for (const auto& [task, w] : weights) {
    auto it = pools_.find(task);
    if (w <= 0 || it == pools_.end() || it->second.empty()) continue;
    total += w;
    tasks_.push_back(task);
    cumulative_.push_back(total);
  }
  if (tasks_.empty()) {
    std::ostringstream os;
    os << "no task can be drawn: weights {";
    for (const auto& [t, w] : weights) os << " " << t << "=" << w;
    os << " }, pools {";
    for (const auto& [t, p] : pools_) os << " " << t << "=" << p.size();
    os << " }";
    throw std::invalid_argument(os.str());
  }
  for (auto& c : cumulative_) c /= total;
}

void add_dagger_pool(std::map<std::string, std::vector<ItemRef>>& pools, std::map<std::string, double>& weights,
                     std::size_t states, double share) {
  if (share > 1) throw std::invalid_argument("dagger share " + std::to_string(share) + " is above 1");
  auto& pool = pools[share < 0 ? "nav" : "dagger"];
  for (std::size_t i = 0; i < states; ++i) pool.push_back({1, i});
  if (share < 0) return;
  const double nav = weights.count("nav") ? weights.at("nav") : 0.0;
  weights["dagger"] = nav * share;
  weights["nav"] = nav * (1 - share);
}

std::string MixtureStream::task_at(std::uint64_t position) const {
  std::mt19937_64 rng(mix_seed(seed_, position));
  // 53 random bits -> [0, 1): the same on every platform (no std::uniform_real_distribution).
  const double u = static_cast<double>(rng() >> 11) * (1.0 / 9007199254740992.0);
  for (size_t i = 0; i < tasks_.size(); ++i)
    if (u < cumulative_[i]) return tasks_[i];
  return tasks_.back();
}

ItemRef MixtureStream::peek(std::string* task) const {
  const std::string t = task_at(state_.position);
  if (task) *task = t;
  const auto& pool = pools_.at(t);
  auto it = state_.taken.find(t);
  const std::uint64_t k = it == state_.taken.end() ? 0 : it->second;
  const std::uint64_t epoch = k / pool.size();
  auto& cache = perms_[t];
  if (cache.second.size() != pool.size() || cache.first != epoch) {
    cache.first = epoch;
    cache.second = data::shuffled_indices(pool.size(), mix_seed(mix_seed(seed_, name_hash(t)), epoch));
  }
  return pool[cache.second[k % pool.size()]];
}

void MixtureStream::advance() {
  const std::string t = task_at(state_.position);
  ++state_.taken[t];
  ++state_.position;
}

}  // namespace insightmap::train
