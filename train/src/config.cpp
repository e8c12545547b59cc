#include "insightmap/train/config.hpp"

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

namespace insightmap::train {
namespace {

using nlohmann::json;

// Reads known keys from a JSON object section and rejects the rest, naming them.
class Section {
 public:
  Section(const json& j, std::string name) : j_(j), name_(std::move(name)) {
    if (!j_.is_object()) throw TrainConfigError("config section '" + name_ + "' must be an object");
  }
  template <typename T>
  void get(const char* key, T& out) {
    seen_.insert(key);
    if (!j_.contains(key)) return;
    try {
      out = j_.at(key).get<T>();
    } catch (const std::exception& e) {
      throw TrainConfigError("config key '" + where(key) + "': " + e.what());
    }
  }
  bool has(const char* key) const { return j_.contains(key); }
  const json& at(const char* key) {
    seen_.insert(key);
    return j_.at(key);
  }
  std::string where(const std::string& key) const { return name_.empty() ? key : name_ + "." + key; }
  void finish() const {
    for (auto it = j_.begin(); it != j_.end(); ++it)
      if (!seen_.count(it.key())) throw TrainConfigError("unknown config key '" + where(it.key()) + "'");
  }

 private:
  const json& j_;
  std::string name_;
  std::set<std::string> seen_;
};

void fail(const std::string& field, const std::string& value, const std::string& why) {
  throw TrainConfigError("config " + field + " = " + value + ": " + why);
}

std::string resolve(const std::string& p, const std::string& base) {
  if (p.empty() || base.empty() || std::filesystem::path(p).is_absolute()) return p;
  return (std::filesystem::path(base) / p).lexically_normal().string();
}

void corpus_from_json(const json& j, data::CorpusConfig& c) {
  Section s(j, "corpus.build");
  s.get("seed", c.seed);
  s.get("scene_first", c.scene_first);
  s.get("scene_last", c.scene_last);
  s.get("examples", c.examples);
  s.get("nav_fraction", c.nav_fraction);
  s.get("qa_weight", c.qa_weight);
  s.get("sqa_weight", c.sqa_weight);
  s.get("ground_weight", c.ground_weight);
  s.get("workers", c.workers);
  s.get("nav_current_px", c.nav.current_px);
  s.get("nav_view_px", c.nav.view_px);
  s.get("nav_map_px", c.nav.map_px);
  s.get("nav_max_history_views", c.nav.max_history_views);
  s.get("nav_long_fraction", c.nav.long_fraction);
  s.get("static_view_px", c.statics.view_px);
  s.get("static_render_px", c.statics.render_px);
  s.get("static_map_px", c.statics.map_px);
  s.get("qa_views", c.statics.qa_views);
  s.get("grounding_views", c.statics.grounding_views);
  std::string variant = tasks::map_variant_name(c.nav.map_variant);
  s.get("map_variant", variant);
  c.nav.map_variant = tasks::parse_map_variant(variant);
  c.statics.map_variant = c.nav.map_variant;
  if (s.has("expert")) {
    try {
      c.nav.expert = data::expert_from_json(s.at("expert"));
    } catch (const std::invalid_argument& e) {
      throw TrainConfigError("config key 'corpus.build.expert': " + std::string(e.what()));
    }
  }
  s.finish();
  c.progress = false;
}

json corpus_to_json(const data::CorpusConfig& c) {
  return json{{"seed", c.seed},
              {"scene_first", c.scene_first},
              {"scene_last", c.scene_last},
              {"examples", c.examples},
              {"nav_fraction", c.nav_fraction},
              {"qa_weight", c.qa_weight},
              {"sqa_weight", c.sqa_weight},
              {"ground_weight", c.ground_weight},
              {"workers", c.workers},
              {"nav_current_px", c.nav.current_px},
              {"nav_view_px", c.nav.view_px},
              {"nav_map_px", c.nav.map_px},
              {"nav_max_history_views", c.nav.max_history_views},
              {"nav_long_fraction", c.nav.long_fraction},
              {"static_view_px", c.statics.view_px},
              {"static_render_px", c.statics.render_px},
              {"static_map_px", c.statics.map_px},
              {"qa_views", c.statics.qa_views},
              {"grounding_views", c.statics.grounding_views},
              {"map_variant", tasks::map_variant_name(c.nav.map_variant)},
              {"expert", data::expert_json(c.nav.expert)}};
}

void diff_rec(const json& a, const json& b, const std::string& path, std::vector<std::string>& out) {
  if (a.is_object() && b.is_object()) {
    std::set<std::string> keys;
    for (auto it = a.begin(); it != a.end(); ++it) keys.insert(it.key());
    for (auto it = b.begin(); it != b.end(); ++it) keys.insert(it.key());
    for (const auto& k : keys) {
      const std::string p = path.empty() ? k : path + "." + k;
      if (!a.contains(k) || !b.contains(k))
        out.push_back(p + " (only in " + std::string(a.contains(k) ? "checkpoint" : "config") + ")");
      else
        diff_rec(a.at(k), b.at(k), p, out);
    }
    return;
  }
  if (a != b) out.push_back(path + " (" + a.dump() + " vs " + b.dump() + ")");
}

}  // namespace

std::map<std::string, double> mixture_weights(const std::string& name) {
  // Static shares as the corpus builder splits them (qa 0.45 : sqa 0.25 : ground 0.30 of 35 %).
  const double nav = 0.65, stat = 0.35;
  const double qa = stat * 0.45, sqa = stat * 0.25, ground = stat * 0.30;
  if (name == "C0" || name == "C1") return {{"nav", 1.0}};
  if (name == "C2") return {{"nav", nav}, {"ground", ground}};
  if (name == "C3") return {{"nav", nav}, {"qa", qa}, {"sqa", sqa}};
  if (name == "C4") return {{"nav", nav}, {"qa", qa}, {"sqa", sqa}, {"ground", ground}};
  throw TrainConfigError("unknown mixture '" + name + "'; known: C0, C1, C2, C3, C4");
}

bool mixture_uses_dagger(const std::string& name) { return name != "C0"; }

void TrainConfig::validate() const {
  if (model_config.empty() && init.empty()) fail("model_config", "\"\"", "a model config or an init checkpoint is required");
  if (corpus.dir.empty()) fail("corpus.dir", "\"\"", "a corpus directory is required");
  if (output.empty()) fail("output", "\"\"", "an output directory is required");
  if (tokenizer_vocab < 300) fail("tokenizer_vocab", std::to_string(tokenizer_vocab), "must be >= 300 (256 bytes + specials)");
  task.validate();
  if (!(optim.lr > 0)) fail("optim.lr", std::to_string(optim.lr), "must be > 0");
  if (optim.beta1 < 0 || optim.beta1 >= 1) fail("optim.beta1", std::to_string(optim.beta1), "must be in [0, 1)");
  if (optim.beta2 < 0 || optim.beta2 >= 1) fail("optim.beta2", std::to_string(optim.beta2), "must be in [0, 1)");
  if (!(optim.eps > 0)) fail("optim.eps", std::to_string(optim.eps), "must be > 0");
  if (optim.weight_decay < 0) fail("optim.weight_decay", std::to_string(optim.weight_decay), "must be >= 0");
  if (optim.warmup_steps < 0) fail("optim.warmup_steps", std::to_string(optim.warmup_steps), "must be >= 0");
  if (optim.min_lr_ratio < 0 || optim.min_lr_ratio > 1)
    fail("optim.min_lr_ratio", std::to_string(optim.min_lr_ratio), "must be in [0, 1]");
  if (batch.accum < 1) fail("batch.accum", std::to_string(batch.accum), "must be >= 1");
  if (batch.token_budget < 16) fail("batch.token_budget", std::to_string(batch.token_budget), "must be >= 16");
  if (batch.max_examples < 1) fail("batch.max_examples", std::to_string(batch.max_examples), "must be >= 1");
  if (loss.lambda_ce < 0) fail("loss.lambda_ce", std::to_string(loss.lambda_ce), "must be >= 0");
  if (loss.lambda_map < 0) fail("loss.lambda_map", std::to_string(loss.lambda_map), "must be >= 0");
  if (vae.steps < 0) fail("vae.steps", std::to_string(vae.steps), "must be >= 0");
  if (vae.batch < 1) fail("vae.batch", std::to_string(vae.batch), "must be >= 1");
  if (vae.images < 1) fail("vae.images", std::to_string(vae.images), "must be >= 1");
  if (!(vae.lr > 0)) fail("vae.lr", std::to_string(vae.lr), "must be > 0");
  if (nav.steps < 0) fail("nav.steps", std::to_string(nav.steps), "must be >= 0");
  if (joint.steps < 0) fail("joint.steps", std::to_string(joint.steps), "must be >= 0");
  if (!(joint.lr > 0) && joint.lr != -1.0f)
    fail("joint.lr", std::to_string(joint.lr), "must be > 0 (or -1: optim.lr)");
  if (joint.warmup_steps < -1)
    fail("joint.warmup_steps", std::to_string(joint.warmup_steps), "must be >= 0 (or -1: optim.warmup_steps)");
  if (joint.continue_optimizer && nav.steps == 0)
    fail("joint.continue_optimizer", "true", "needs a navigation stage to continue (nav.steps = 0)");
  if (loss.length_reweight != "sqrt" && loss.length_reweight != "split" && loss.length_reweight != "none")
    fail("loss.length_reweight", "\"" + loss.length_reweight + "\"", "known: \"sqrt\" (or true), \"split\", \"none\" (or false)");
  if (eval.nav_probe_states < 0) fail("eval.nav_probe_states", std::to_string(eval.nav_probe_states), "must be >= 0");
  if (eval.closed_loop_episodes < 0)
    fail("eval.closed_loop_episodes", std::to_string(eval.closed_loop_episodes), "must be >= 0");
  if (eval.closed_loop_scenes < 1)
    fail("eval.closed_loop_scenes", std::to_string(eval.closed_loop_scenes), "must be >= 1");
  if (eval.closed_loop_max_steps < 1)
    fail("eval.closed_loop_max_steps", std::to_string(eval.closed_loop_max_steps), "must be >= 1");
  if (dagger.episodes < 0) fail("dagger.episodes", std::to_string(dagger.episodes), "must be >= 0");
  if (dagger.max_steps < 1) fail("dagger.max_steps", std::to_string(dagger.max_steps), "must be >= 1");
  if (dagger.beta < 0 || dagger.beta > 1) fail("dagger.beta", std::to_string(dagger.beta), "must be in [0, 1]");
  if (dagger.record != "errors" && dagger.record != "all")
    fail("dagger.record", dagger.record, "must be \"errors\" or \"all\"");
  if (dagger.share > 1) fail("dagger.share", std::to_string(dagger.share), "must be <= 1 (< 0: pooled with the corpus)");
  if (dagger.scene_last < dagger.scene_first)
    fail("dagger.scene_last", std::to_string(dagger.scene_last), "must be >= dagger.scene_first");
  mixture_weights(ablation.mixture);
  for (const auto& [task, w] : ablation.weights) {
    tasks::parse_task(task);
    if (w < 0) fail("ablation.weights." + task, std::to_string(w), "must be >= 0");
  }
  if (checkpoint_every < 1) fail("checkpoint_every", std::to_string(checkpoint_every), "must be >= 1");
  if (keep_checkpoints < 1) fail("keep_checkpoints", std::to_string(keep_checkpoints), "must be >= 1");
  if (eval_every < 0) fail("eval_every", std::to_string(eval_every), "must be >= 0");
  if (eval_examples < 0) fail("eval_examples", std::to_string(eval_examples), "must be >= 0");
  if (log_every < 1) fail("log_every", std::to_string(log_every), "must be >= 1");
  if (threads < 1) fail("threads", std::to_string(threads), "must be >= 1");
  if (grow.llm_layers < 0) fail("grow.llm_layers", std::to_string(grow.llm_layers), "must be >= 0");
  if (grow.vit_layers < 0) fail("grow.vit_layers", std::to_string(grow.vit_layers), "must be >= 0");
  if ((grow.llm_layers > 0 || grow.vit_layers > 0) && init.empty())
    fail("grow", "{...}", "growth needs an init checkpoint to grow from");
}

TrainConfig TrainConfig::from_json(const json& j, const std::string& base_dir) {
  TrainConfig c;
  Section s(j, "");
  s.get("model_config", c.model_config);
  s.get("init", c.init);
  s.get("vae_init", c.vae_init);
  s.get("output", c.output);
  s.get("seed", c.seed);
  s.get("tokenizer_vocab", c.tokenizer_vocab);
  s.get("checkpoint_every", c.checkpoint_every);
  s.get("keep_checkpoints", c.keep_checkpoints);
  s.get("eval_every", c.eval_every);
  s.get("eval_examples", c.eval_examples);
  s.get("log_every", c.log_every);
  s.get("threads", c.threads);
  if (s.has("corpus")) {
    Section cs(s.at("corpus"), "corpus");
    cs.get("dir", c.corpus.dir);
    cs.get("build_if_missing", c.corpus.build_if_missing);
    if (cs.has("build")) corpus_from_json(cs.at("build"), c.corpus.build);
    cs.finish();
  }
  c.corpus.build.progress = false;
  if (s.has("task")) {
    try {
      c.task = tasks::task_config_from_json(s.at("task"));
    } catch (const std::exception& e) {
      throw TrainConfigError(std::string("config section 'task': ") + e.what());
    }
  }
  if (s.has("optim")) {
    Section o(s.at("optim"), "optim");
    o.get("lr", c.optim.lr);
    o.get("beta1", c.optim.beta1);
    o.get("beta2", c.optim.beta2);
    o.get("eps", c.optim.eps);
    o.get("weight_decay", c.optim.weight_decay);
    o.get("decay_1d", c.optim.decay_1d);
    o.get("warmup_steps", c.optim.warmup_steps);
    o.get("min_lr_ratio", c.optim.min_lr_ratio);
    o.get("grad_clip", c.optim.grad_clip);
    o.finish();
  }
  if (s.has("batch")) {
    Section b(s.at("batch"), "batch");
    b.get("accum", c.batch.accum);
    b.get("token_budget", c.batch.token_budget);
    b.get("max_examples", c.batch.max_examples);
    b.finish();
  }
  if (s.has("loss")) {
    Section l(s.at("loss"), "loss");
    l.get("lambda_ce", c.loss.lambda_ce);
    l.get("lambda_map", c.loss.lambda_map);
    l.get("map_loss", c.loss.map_loss);
    nlohmann::json rw = c.loss.length_reweight;
    l.get("length_reweight", rw);
    if (rw.is_boolean()) c.loss.length_reweight = rw.get<bool>() ? "sqrt" : "none";
    else if (rw.is_string()) c.loss.length_reweight = rw.get<std::string>();
    else throw TrainConfigError("config loss.length_reweight = " + rw.dump() +
                                ": must be \"sqrt\" (or true), \"split\" or \"none\" (or false)");
    l.finish();
  }
  if (s.has("vae")) {
    Section v(s.at("vae"), "vae");
    v.get("steps", c.vae.steps);
    v.get("batch", c.vae.batch);
    v.get("lr", c.vae.lr);
    v.get("beta", c.vae.beta);
    v.get("images", c.vae.images);
    v.get("groups", c.vae.groups);
    v.finish();
  }
  if (s.has("nav")) {
    Section n(s.at("nav"), "nav");
    n.get("steps", c.nav.steps);
    n.finish();
  }
  if (s.has("grow")) {
    Section g(s.at("grow"), "grow");
    g.get("llm_layers", c.grow.llm_layers);
    g.get("vit_layers", c.grow.vit_layers);
    g.finish();
  }
  if (s.has("joint")) {
    Section n(s.at("joint"), "joint");
    n.get("steps", c.joint.steps);
    n.get("continue_optimizer", c.joint.continue_optimizer);
    n.get("lr", c.joint.lr);
    n.get("warmup_steps", c.joint.warmup_steps);
    n.finish();
  }
  if (s.has("dagger")) {
    Section d(s.at("dagger"), "dagger");
    d.get("episodes", c.dagger.episodes);
    d.get("max_steps", c.dagger.max_steps);
    d.get("beta", c.dagger.beta);
    d.get("scene_first", c.dagger.scene_first);
    d.get("scene_last", c.dagger.scene_last);
    d.get("seed", c.dagger.seed);
    d.get("record", c.dagger.record);
    d.get("share", c.dagger.share);
    d.finish();
  }
  if (s.has("eval")) {
    Section e(s.at("eval"), "eval");
    e.get("nav_probe_states", c.eval.nav_probe_states);
    e.get("closed_loop_episodes", c.eval.closed_loop_episodes);
    e.get("closed_loop_scenes", c.eval.closed_loop_scenes);
    e.get("closed_loop_max_steps", c.eval.closed_loop_max_steps);
    e.get("closed_loop_seed", c.eval.closed_loop_seed);
    e.finish();
  }
  if (s.has("ablation")) {
    Section a(s.at("ablation"), "ablation");
    std::string gen = c.ablation.gen_frozen ? "frozen" : "trainable";
    a.get("gen_branch", gen);
    if (gen != "frozen" && gen != "trainable")
      throw TrainConfigError("config ablation.gen_branch = '" + gen + "'; known: frozen, trainable");
    c.ablation.gen_frozen = gen == "frozen";
    a.get("mixture", c.ablation.mixture);
    a.get("weights", c.ablation.weights);
    a.finish();
  }
  s.finish();
  if (c.ablation.weights.empty()) c.ablation.weights = mixture_weights(c.ablation.mixture);
  c.model_config = resolve(c.model_config, base_dir);
  c.init = resolve(c.init, base_dir);
  c.vae_init = resolve(c.vae_init, base_dir);
  c.validate();
  return c;
}

TrainConfig TrainConfig::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw TrainConfigError("cannot open train config '" + path + "'");
  json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw TrainConfigError("train config '" + path + "' is not valid JSON: " + e.what());
  }
  try {
    return from_json(j);
  } catch (const std::exception& e) {
    throw TrainConfigError(path + ": " + e.what());
  }
}

json TrainConfig::to_json() const {
  return json{
      {"model_config", model_config},
      {"init", init},
      {"vae_init", vae_init},
      {"grow", {{"llm_layers", grow.llm_layers}, {"vit_layers", grow.vit_layers}}},
      {"output", output},
      {"seed", seed},
      {"tokenizer_vocab", tokenizer_vocab},
      {"corpus", {{"dir", corpus.dir}, {"build_if_missing", corpus.build_if_missing}, {"build", corpus_to_json(corpus.build)}}},
      {"task", tasks::task_config_to_json(task)},
      {"optim",
       {{"lr", optim.lr},
        {"beta1", optim.beta1},
        {"beta2", optim.beta2},
        {"eps", optim.eps},
        {"weight_decay", optim.weight_decay},
        {"decay_1d", optim.decay_1d},
        {"warmup_steps", optim.warmup_steps},
        {"min_lr_ratio", optim.min_lr_ratio},
        {"grad_clip", optim.grad_clip}}},
      {"batch", {{"accum", batch.accum}, {"token_budget", batch.token_budget}, {"max_examples", batch.max_examples}}},
      {"loss",
       {{"lambda_ce", loss.lambda_ce},
        {"lambda_map", loss.lambda_map},
        {"map_loss", loss.map_loss},
        // true / false for "sqrt" / "none", as configs (and checkpoints) written before "split" say
        {"length_reweight", loss.length_reweight == "sqrt"   ? nlohmann::json(true)
                            : loss.length_reweight == "none" ? nlohmann::json(false)
                                                             : nlohmann::json(loss.length_reweight)}}},
      {"vae",
       {{"steps", vae.steps},
        {"batch", vae.batch},
        {"lr", vae.lr},
        {"beta", vae.beta},
        {"images", vae.images},
        {"groups", vae.groups}}},
      {"nav", {{"steps", nav.steps}}},
      {"joint",
       {{"steps", joint.steps},
        {"continue_optimizer", joint.continue_optimizer},
        {"lr", joint.lr},
        {"warmup_steps", joint.warmup_steps}}},
      {"dagger",
       {{"episodes", dagger.episodes},
        {"max_steps", dagger.max_steps},
        {"beta", dagger.beta},
        {"scene_first", dagger.scene_first},
        {"scene_last", dagger.scene_last},
        {"seed", dagger.seed},
        {"record", dagger.record},
        {"share", dagger.share}}},
      {"ablation",
       {{"gen_branch", ablation.gen_frozen ? "frozen" : "trainable"},
        {"mixture", ablation.mixture},
        {"weights", ablation.weights}}},
      {"eval",
       {{"nav_probe_states", eval.nav_probe_states},
        {"closed_loop_episodes", eval.closed_loop_episodes},
        {"closed_loop_scenes", eval.closed_loop_scenes},
        {"closed_loop_max_steps", eval.closed_loop_max_steps},
        {"closed_loop_seed", eval.closed_loop_seed}}},
      {"checkpoint_every", checkpoint_every},
      {"keep_checkpoints", keep_checkpoints},
      {"eval_every", eval_every},
      {"eval_examples", eval_examples},
      {"log_every", log_every},
      {"threads", threads}};
}

std::string config_diff(const json& a, const json& b) {
  std::vector<std::string> out;
  diff_rec(a, b, "", out);
  std::ostringstream os;
  for (size_t i = 0; i < out.size(); ++i) os << (i ? "; " : "") << out[i];
  return os.str();
}

}  // namespace insightmap::train
