#include "insightmap/train/probe.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

namespace insightmap::train {

std::vector<std::size_t> select_probe_states(const std::vector<ProbeCandidate>& candidates, int count) {
  if (count <= 0 || candidates.empty()) return {};
  // Episodes in order of first appearance; each one's states in step order.
  std::vector<std::vector<const ProbeCandidate*>> episodes;
  std::map<std::string, std::size_t> slot;
  for (const auto& c : candidates) {
    // An example without an episode id is an episode of its own ('#' never starts a real id).
    std::string key = c.episode;
    if (key.empty()) key.append(1, '#').append(std::to_string(c.index));
    const auto [it, fresh] = slot.emplace(std::move(key), episodes.size());
    if (fresh) episodes.emplace_back();
    episodes[it->second].push_back(&c);
  }
  for (auto& e : episodes)
    std::stable_sort(e.begin(), e.end(), [](const ProbeCandidate* a, const ProbeCandidate* b) { return a->step < b->step; });
  const std::size_t want = static_cast<std::size_t>(count);
  const std::size_t per = (want + episodes.size() - 1) / episodes.size();  // ceil(count / E)
  std::vector<std::size_t> out;
  for (std::size_t j = 0; j < per && out.size() < want; ++j)
    for (const auto& e : episodes) {
      const std::size_t k = std::min(per, e.size());
      if (j >= k) continue;
      out.push_back(e[(2 * j + 1) * e.size() / (2 * k)]->index);
      if (out.size() == want) break;
    }
  return out;
}

std::vector<tasks::MacroAction> macro_classes(const tasks::MacroConfig& macro) {
  std::vector<tasks::MacroAction> out = {{spatial::Action::stop, 1}};
  for (auto a : {spatial::Action::move_forward, spatial::Action::turn_left, spatial::Action::turn_right})
    for (int s = 1; s <= macro.max_steps; ++s) out.push_back({a, s});
  return out;
}

int NavProbeScore::support(std::size_t c) const {
  int n = 0;
  for (int v : confusion.at(c)) n += v;
  return n;
}

double NavProbeScore::recall(std::size_t c) const {
  const int n = support(c);
  return n ? static_cast<double>(confusion.at(c).at(c)) / n : std::numeric_limits<double>::quiet_NaN();
}

nlohmann::json NavProbeScore::to_json() const {
  nlohmann::json rec = nlohmann::json::object(), sup = nlohmann::json::object();
  for (std::size_t c = 0; c < classes.size(); ++c) {
    sup[classes[c]] = support(c);
    const double r = recall(c);
    rec[classes[c]] = std::isnan(r) ? nlohmann::json(nullptr) : nlohmann::json(r);
  }
  auto cols = classes;
  cols.push_back("unparsed");
  return {{"count", count}, {"accuracy", accuracy()}, {"classes", classes}, {"columns", cols},
          {"confusion", confusion}, {"support", sup}, {"recall", rec}};
}

NavProbeScore score_nav_probe(const std::vector<tasks::MacroAction>& expert,
                              const std::vector<std::optional<tasks::MacroAction>>& predicted,
                              const tasks::MacroConfig& macro) {
  if (expert.size() != predicted.size())
    throw std::invalid_argument("score_nav_probe: " + std::to_string(expert.size()) + " expert labels but " +
                                std::to_string(predicted.size()) + " predictions");
  const auto classes = macro_classes(macro);
  auto class_of = [&](const tasks::MacroAction& a) -> int {
    for (std::size_t c = 0; c < classes.size(); ++c)
      if (classes[c] == a) return static_cast<int>(c);
    return -1;
  };
  NavProbeScore s;
  for (const auto& c : classes) s.classes.push_back(tasks::format_macro_action(c, macro));
  s.confusion.assign(classes.size(), std::vector<int>(classes.size() + 1, 0));
  const int unparsed = static_cast<int>(classes.size());
  for (std::size_t i = 0; i < expert.size(); ++i) {
    const int row = class_of(expert[i]);
    if (row < 0)
      throw std::invalid_argument("score_nav_probe: expert label " + std::to_string(i) + " (action " +
                                  std::to_string(static_cast<int>(expert[i].type)) + ", " +
                                  std::to_string(expert[i].steps) + " steps) is outside the macro grid");
    const int col = predicted[i] ? class_of(*predicted[i]) : -1;
    ++s.confusion[static_cast<std::size_t>(row)][static_cast<std::size_t>(col < 0 ? unparsed : col)];
    s.correct += col == row;
    ++s.count;
  }
  return s;
}

}  // namespace insightmap::train
