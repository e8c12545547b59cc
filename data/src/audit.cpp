#include "insightmap/data/audit.hpp"

#include "insightmap/tasks/context.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace insightmap::data {

namespace {

struct Label {
  int type = 0;
  int steps = 0;
  std::string key() const { return std::to_string(type) + "x" + std::to_string(steps); }
};

// H(a | context) in nats and the accuracy of the best predictor from the context alone.
std::pair<double, double> conditional(const std::map<std::string, std::map<std::string, std::size_t>>& table,
                                      std::size_t n) {
  double h = 0.0, correct = 0.0;
  for (const auto& [ctx, counts] : table) {
    std::size_t total = 0, best = 0;
    for (const auto& [a, c] : counts) {
      total += c;
      best = std::max(best, c);
    }
    for (const auto& [a, c] : counts) {
      const double p = static_cast<double>(c) / static_cast<double>(total);
      h -= static_cast<double>(c) / static_cast<double>(n) * std::log(p);
    }
    correct += static_cast<double>(best);
  }
  return {h, n ? correct / static_cast<double>(n) : 0.0};
}

std::string pct(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f %%", 100.0 * v);
  return b;
}

}  // namespace

LabelAudit audit_labels(const Dataset& ds, double turn_step_deg, double forward_step_m) {
  // episode id -> step -> (label, goal share)
  std::map<std::string, std::map<int, std::pair<Label, double>>> eps;
  for (std::size_t i : ds.indices_of(tasks::TaskKind::navigation)) {
    const nlohmann::json m = ds.get_meta(i);
    const nlohmann::json& meta = m["meta"];
    Label l{m["action"]["type"].get<int>(), m["action"]["steps"].get<int>()};
    eps[meta.value("episode_id", std::string())][meta.value("step", 0)] = {l, meta.value("goal_pixel_share", -1.0)};
  }
  LabelAudit a;
  a.episodes = eps.size();
  std::size_t stops = 0, moves = 0, single = 0, turns = 0, reversals = 0, immediate = 0;
  std::size_t stop_eps = 0, visible = 0, recorded = 0;
  double turn_steps = 0.0, forward_steps = 0.0;
  std::map<std::string, std::map<std::string, std::size_t>> h0, h1, h2;
  for (const auto& [eid, steps] : eps) {
    std::string prev = "start", prev2 = "start";
    int last_turn = 0;
    int last_type = -1;
    for (const auto& [t, lg] : steps) {
      const auto& [l, share] = lg;
      const std::string k = l.key();
      ++a.mix[k];
      ++a.macros;
      h0[""][k]++;
      h1[prev][k]++;
      h2[prev2 + "|" + prev][k]++;
      if (l.type == 0) {
        ++stops;
        ++stop_eps;
        if (share >= 0.0) {
          ++recorded;
          visible += share > 0.0;
        }
      } else {
        ++moves;
        single += l.steps == 1;
      }
      if (l.type == 1) forward_steps += l.steps;
      if (l.type == 2 || l.type == 3) {
        ++turns;
        turn_steps += l.steps;
        reversals += last_turn != 0 && l.type != last_turn;
        immediate += (last_type == 2 || last_type == 3) && l.type != last_type;
        last_turn = l.type;
      }
      last_type = l.type;
      prev2 = prev;
      prev = k;
    }
  }
  const auto n = a.macros;
  auto share = [](std::size_t x, std::size_t of) { return of ? static_cast<double>(x) / static_cast<double>(of) : 0.0; };
  a.stop_share = share(stops, n);
  a.single_step_share = share(single, moves);
  a.turn_reversal_share = share(reversals, turns);
  a.immediate_reversal_share = share(immediate, turns);
  if (recorded > 0 && recorded == stop_eps) a.goal_visible_at_stop = share(visible, recorded);
  std::tie(a.entropy, a.majority_acc) = conditional(h0, n);
  std::tie(a.entropy_given_prev, a.prev_acc_cap) = conditional(h1, n);
  std::tie(a.entropy_given_prev2, a.prev2_acc_cap) = conditional(h2, n);
  if (a.episodes) {
    a.turn_deg_per_episode = turn_steps * turn_step_deg / static_cast<double>(a.episodes);
    a.forward_m_per_episode = forward_steps * forward_step_m / static_cast<double>(a.episodes);
  }
  return a;
}

nlohmann::json LabelAudit::to_json() const {
  return {{"episodes", episodes},
          {"macros", macros},
          {"mix", mix},
          {"stop_share", stop_share},
          {"single_step_share", single_step_share},
          {"turn_reversal_share", turn_reversal_share},
          {"immediate_reversal_share", immediate_reversal_share},
          {"goal_visible_at_stop", goal_visible_at_stop},
          {"entropy_nats", entropy},
          {"entropy_given_prev_nats", entropy_given_prev},
          {"entropy_given_prev2_nats", entropy_given_prev2},
          {"majority_acc", majority_acc},
          {"prev_acc_cap", prev_acc_cap},
          {"prev2_acc_cap", prev2_acc_cap},
          {"turn_deg_per_episode", turn_deg_per_episode},
          {"forward_m_per_episode", forward_m_per_episode},
          {"failed_gates", failed_gates()}};
}

std::vector<std::string> LabelAudit::failed_gates() const {
  std::vector<std::string> out;
  if (macros == 0) return {"no navigation examples"};
  if (!(turn_reversal_share < 0.10)) out.push_back("turn reversals " + pct(turn_reversal_share) + " (gate < 10 %)");
  if (!(single_step_share < 0.25)) out.push_back("single-step macros " + pct(single_step_share) + " (gate < 25 %)");
  if (goal_visible_at_stop < 0.0) out.push_back("goal in view at STOP not recorded by this corpus (gate > 90 %)");
  else if (!(goal_visible_at_stop > 0.90))
    out.push_back("goal in view at STOP " + pct(goal_visible_at_stop) + " of episodes (gate > 90 %)");
  return out;
}

}  // namespace insightmap::data
