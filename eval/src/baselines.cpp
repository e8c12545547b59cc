// Baselines and controls: random, forward-until-blocked, expert, model (and blind), MFA, random box.
#include "insightmap/eval/baselines.hpp"

#include "insightmap/spatial/expert.hpp"
#include "insightmap/tasks/grounding.hpp"

#include <algorithm>
#include <chrono>
#include <map>
#include <stdexcept>

namespace insightmap::eval {

namespace {

int macro_index(const tasks::MacroAction& a, int max_steps) {
  switch (a.type) {
    case spatial::Action::stop: return 0;
    case spatial::Action::move_forward: return a.steps;
    case spatial::Action::turn_left: return max_steps + a.steps;
    case spatial::Action::turn_right: return 2 * max_steps + a.steps;
  }
  return 0;
}

class RandomPolicy final : public NavPolicy {
 public:
  RandomPolicy(std::vector<double> freq, const tasks::MacroConfig& macro) : freq_(std::move(freq)), macro_(macro) {
    if (static_cast<int>(freq_.size()) != 1 + 3 * macro_.max_steps)
      throw std::invalid_argument("random policy: " + std::to_string(freq_.size()) + " frequencies for " +
                                  std::to_string(1 + 3 * macro_.max_steps) + " macro-actions");
  }
  std::string name() const override { return "random"; }
  void begin_episode(const BenchScene&, const data::NavEpisode&, std::uint64_t seed) override { rng_.seed(seed); }
  NavDecision act(const NavStepInput&) override {
    std::discrete_distribution<int> d(freq_.begin(), freq_.end());
    NavDecision out;
    out.action = macro_of_index(d(rng_), macro_.max_steps);
    out.text = tasks::format_macro_action(out.action, macro_);
    return out;
  }

 private:
  std::vector<double> freq_;
  tasks::MacroConfig macro_;
  std::mt19937_64 rng_;
};

class ForwardPolicy final : public NavPolicy {
 public:
  explicit ForwardPolicy(const tasks::MacroConfig& macro) : macro_(macro) {}
  std::string name() const override { return "forward"; }
  void begin_episode(const BenchScene&, const data::NavEpisode&, std::uint64_t) override {}
  NavDecision act(const NavStepInput& in) override {
    NavDecision out;
    out.action = in.last_collided ? tasks::MacroAction{spatial::Action::stop, 1}
                                  : tasks::MacroAction{spatial::Action::move_forward, macro_.max_steps};
    out.text = tasks::format_macro_action(out.action, macro_);
    return out;
  }

 private:
  tasks::MacroConfig macro_;
};

class ExpertPolicy final : public NavPolicy {
 public:
  explicit ExpertPolicy(const data::NavConfig& nav) : macro_(nav.macro), nav_(nav) {}
  std::string name() const override { return "expert"; }
  void begin_episode(const BenchScene& bs, const data::NavEpisode& ep, std::uint64_t) override {
    ep_ = &ep;
    plan_ = tasks::group_actions(ep.actions, macro_);
    on_plan_ = true;
    // The expert the episode's corpus was built with (corpus.json's nav.expert).
    expert_ = std::make_unique<spatial::ShortestPathExpert>(
        data::corpus_expert(*bs.scene, *bs.sim, ep.episode, ep.goal_object, nav_));
  }
  NavDecision act(const NavStepInput& in) override {
    NavDecision out;
    const spatial::AgentState& now = in.scene->sim->state();
    const auto t = static_cast<std::size_t>(in.macro_step);
    if (on_plan_ && t < plan_.size()) {
      // The plan holds while the agent stands where the corpus' rollout stood (the simulator is
      // deterministic, so it always does unless the episode was altered).
      const spatial::AgentState& want = ep_->trajectory.at(static_cast<std::size_t>(plan_[t].first));
      if ((want.position - now.position).norm() < 1e-4f && std::abs(want.yaw - now.yaw) < 1e-4f) {
        out.action = plan_[t].action;
      } else {
        on_plan_ = false;
      }
    } else {
      on_plan_ = false;
    }
    if (!on_plan_) out.action = tasks::MacroAction{expert_->next_action(now.position.head<2>(), now.yaw), 1};
    out.text = tasks::format_macro_action(out.action, macro_);
    return out;
  }

 private:
  tasks::MacroConfig macro_;
  data::NavConfig nav_;
  const data::NavEpisode* ep_ = nullptr;
  std::vector<tasks::MacroStep> plan_;
  bool on_plan_ = true;
  std::unique_ptr<spatial::ShortestPathExpert> expert_;
};

class ModelPolicy final : public NavPolicy {
 public:
  ModelPolicy(const LoadedModel& m, std::string name, int decode_tokens)
      : name_(std::move(name)),
        agent_(m.bagel, tasks::ModelInputs{&m.bagel.cfg, &m.tokenizer, &m.vae}, m.task,
               tasks::DecodeOptions{decode_tokens, true}) {}
  std::string name() const override { return name_; }
  bool needs_memory() const override { return true; }
  void begin_episode(const BenchScene&, const data::NavEpisode&, std::uint64_t) override {}
  NavDecision act(const NavStepInput& in) override {
    if (in.nav == nullptr) throw std::logic_error("model policy: the harness gave no navigation input");
    const tasks::NavStep s = agent_.act(*in.nav);
    NavDecision out;
    out.action = s.action;
    out.text = s.reply.text;
    out.parse_ok = s.parse.ok;
    out.parse_note = s.parse.ok ? s.parse.note : s.parse.reason;
    out.ms = s.reply.ms;
    out.context_tokens = s.reply.context_tokens;
    return out;
  }

 private:
  std::string name_;
  tasks::NavAgent agent_;
};

Box3 to_box3(const tasks::CameraBox& b) {
  return Box3{b.centre_cam.x(), b.centre_cam.y(), b.centre_cam.z(), b.size_cam.x(), b.size_cam.y(), b.size_cam.z()};
}

const Eigen::Isometry3f& pose_of_label(const data::Example& ex, int label) {
  for (std::size_t i = 0; i < ex.views.size(); ++i)
    if (ex.views[i].label == label && i < ex.view_poses.size()) return ex.view_poses[i];
  throw std::invalid_argument("example " + ex.id + ": no view with label " + std::to_string(label));
}

}  // namespace

tasks::MacroAction macro_of_index(int index, int max_steps) {
  if (index <= 0) return {spatial::Action::stop, 1};
  if (index <= max_steps) return {spatial::Action::move_forward, index};
  if (index <= 2 * max_steps) return {spatial::Action::turn_left, index - max_steps};
  if (index <= 3 * max_steps) return {spatial::Action::turn_right, index - 2 * max_steps};
  throw std::invalid_argument("macro index " + std::to_string(index) + " outside 0.." + std::to_string(3 * max_steps));
}

std::vector<double> expert_macro_frequencies(const std::vector<const data::NavEpisode*>& episodes,
                                             const tasks::MacroConfig& macro) {
  std::vector<double> f(static_cast<std::size_t>(1 + 3 * macro.max_steps), 0.0);
  double n = 0;
  for (const auto* ep : episodes)
    for (const auto& m : tasks::group_actions(ep->actions, macro)) {
      f[static_cast<std::size_t>(macro_index(m.action, macro.max_steps))] += 1.0;
      n += 1.0;
    }
  if (n == 0) std::fill(f.begin(), f.end(), 1.0);
  return f;
}

std::unique_ptr<NavPolicy> make_random_policy(std::vector<double> frequencies, const tasks::MacroConfig& macro) {
  return std::make_unique<RandomPolicy>(std::move(frequencies), macro);
}
std::unique_ptr<NavPolicy> make_forward_policy(const tasks::MacroConfig& macro) {
  return std::make_unique<ForwardPolicy>(macro);
}
std::unique_ptr<NavPolicy> make_expert_policy(const data::NavConfig& nav) {
  return std::make_unique<ExpertPolicy>(nav);
}
std::unique_ptr<NavPolicy> make_model_policy(const LoadedModel& model, const std::string& name, int decode_tokens) {
  if (!is_model_policy(name)) throw std::invalid_argument("model policy name '" + name + "'; known: model, blind");
  return std::make_unique<ModelPolicy>(model, name, decode_tokens);
}

std::string most_frequent_answer(const std::vector<data::Example>& examples) {
  std::map<std::string, int> counts;
  for (const auto& ex : examples)
    if (!ex.answers.empty()) ++counts[ex.answers[0]];
  std::string best;
  int n = 0;
  for (const auto& [a, c] : counts)  // map order: ties keep the smallest string
    if (c > n) {
      best = a;
      n = c;
    }
  return best;
}

GroundItem ground_truth_item(const data::Example& ex, const spatial::Scene& scene) {
  GroundItem g;
  g.gt = to_box3(ex.box);
  const Eigen::Isometry3f& T = pose_of_label(ex, ex.box.frame);
  for (const auto& o : scene.objects)
    g.proposals.push_back(to_box3(tasks::world_box_to_camera(tasks::WorldBox{o.box_min, o.box_max}, T, ex.box.frame)));
  return g;
}

Box3 box_in_target_frame(const tasks::CameraBox& pred, const data::Example& ex) {
  if (pred.frame == ex.box.frame) return to_box3(pred);
  const tasks::WorldBox wb = tasks::camera_box_to_world(pred, pose_of_label(ex, pred.frame));
  return to_box3(tasks::world_box_to_camera(wb, pose_of_label(ex, ex.box.frame), ex.box.frame));
}

Box3 random_category_box(const data::Example& ex, const spatial::Scene& scene, std::mt19937_64& rng) {
  const int id = ex.meta.at("object_id").get<int>();
  const spatial::ObjectInfo* target = scene.find_object(id);
  if (target == nullptr) throw std::invalid_argument("example " + ex.id + ": object " + std::to_string(id) + " not in scene");
  std::vector<const spatial::ObjectInfo*> same;
  for (const auto& o : scene.objects)
    if (o.category == target->category) same.push_back(&o);
  std::uniform_int_distribution<std::size_t> d(0, same.size() - 1);
  const spatial::ObjectInfo* o = same[d(rng)];
  return to_box3(tasks::world_box_to_camera(tasks::WorldBox{o->box_min, o->box_max}, pose_of_label(ex, ex.box.frame),
                                            ex.box.frame));
}

}  // namespace insightmap::eval
