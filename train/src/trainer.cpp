#include "insightmap/train/trainer.hpp"

#include "insightmap/train/dist.hpp"
#include "insightmap/train/progress.hpp"

#include "insightmap/data/corpus.hpp"
#include "insightmap/model/adamw.hpp"
#include "insightmap/model/grow.hpp"
#include "insightmap/tasks/packed_adapter.hpp"

#include <omp.h>
#include <unistd.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <set>
#include <sstream>

namespace insightmap::train {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Into a checkpoint's temporary directory (save_checkpoint renames the whole directory into place).
void write_json_file(const std::string& path, const json& j) {
  std::ofstream out(path);
  out << j.dump(1) << "\n";
  if (!out) throw std::runtime_error("cannot write " + path);
}

volatile std::sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

const std::vector<std::string> kStages = {"vae", "nav", "dagger", "joint"};
// Config keys --resume does not compare: where files go, speed, logging and measurements.
const char* const kNotFingerprinted[] = {"output", "threads", "log_every", "keep_checkpoints", "eval"};
int stage_id(const std::string& s) {
  for (size_t i = 0; i < kStages.size(); ++i)
    if (kStages[i] == s) return static_cast<int>(i);
  return -1;
}

bool is_gen_branch(const std::string& name) {
  return name.find("_moe_gen") != std::string::npos || name.rfind("vae2llm.", 0) == 0 ||
         name.rfind("llm2vae.", 0) == 0 || name.rfind("time_embedder.", 0) == 0 ||
         name.rfind("latent_pos_embed.", 0) == 0;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

json EvalResult::to_json() const {
  return json{{"eval_nav", nav},           {"eval_nav_action_acc", nav_action_acc}, {"eval_qa", qa},
              {"eval_qa_em", qa_em},       {"eval_ground", ground},                 {"eval_ground_acc25", ground_acc25}};
}

Trainer::Trainer(TrainConfig config, std::ostream& log, RunOptions options)
    : cfg_(std::move(config)), log_(log), opt_(std::move(options)) {
  omp_set_num_threads(cfg_.threads);
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  fs::create_directories(cfg_.output + "/checkpoints");
  if (!opt_.resume.empty()) {
    resumed_ = load_checkpoint(opt_.resume);
    const json now = config_fingerprint();
    json then = resumed_->state.train_config;
    // Read through today's parser, so keys added since the checkpoint was written take their
    // defaults (which keep the old behaviour) instead of reading as a difference.
    try {
      then = TrainConfig::from_json(then).to_json();
    } catch (const std::exception&) {
      // not parseable any more: compared as stored, and the difference is listed below
    }
    for (const char* k : kNotFingerprinted) then.erase(k);
    if (then != now)
      throw CheckpointError("checkpoint '" + opt_.resume + "' was trained with a different config: " +
                            config_diff(then, now));
    state_ = resumed_->state;
    // A stage-nav / stage-dagger checkpoint of a run whose joint stage continues the nav stage's
    // optimiser carries that state in its moments.
    if (cfg_.joint.continue_optimizer && state_.extra.contains("carry_optimizer_step"))
      carry_ = OptimCarry{state_.extra.at("carry_optimizer_step").get<int>(), std::move(resumed_->exp_avg),
                          std::move(resumed_->exp_avg_sq)};
  }
  prepare_corpus();
  prepare_model();
  metrics_ = std::make_unique<MetricsLog>(cfg_.output + "/metrics.jsonl", resumed_ ? state_.global_step : -1);
  state_.train_config = cfg_.to_json();
}

Trainer::~Trainer() = default;

json Trainer::config_fingerprint() const {
  json j = cfg_.to_json();
  for (const char* k : kNotFingerprinted) j.erase(k);
  return j;
}

bool Trainer::progress_tty() const {
  return opt_.progress_tty < 0 ? ::isatty(STDERR_FILENO) != 0 : opt_.progress_tty > 0;
}

bool Trainer::stop_requested() const {
  return g_stop != 0 || (opt_.max_steps >= 0 && steps_this_run_ >= opt_.max_steps);
}

std::string Trainer::checkpoint_dir(const std::string& name) const { return cfg_.output + "/checkpoints/" + name; }

void Trainer::prepare_corpus() {
  auto& d = Dist::get();
  const std::string manifest = cfg_.corpus.dir + "/" + data::kManifestName;
  if (!fs::exists(manifest)) {
    if (!cfg_.corpus.build_if_missing)
      throw std::runtime_error("corpus '" + cfg_.corpus.dir + "' has no " + data::kManifestName +
                               " and corpus.build_if_missing is false");
    if (d.is_root()) {
      log_ << "building corpus " << cfg_.corpus.dir << " (" << cfg_.corpus.build.examples << " examples, scenes "
           << cfg_.corpus.build.scene_first << ".." << cfg_.corpus.build.scene_last << ", seed "
           << cfg_.corpus.build.seed << ")\n";
      const auto rep = data::build_corpus(cfg_.corpus.build, cfg_.corpus.dir, &log_);
      log_ << "corpus built: " << rep.examples << " examples in " << std::fixed << std::setprecision(1)
           << rep.seconds << " s\n";
    }
    d.barrier();
  }
  corpus_ = std::make_unique<data::Dataset>(cfg_.corpus.dir);
  // Held-out examples: those of validation scenes (split != train), in corpus order, round-robin
  // over the tasks so every metric gets examples.
  std::map<std::string, std::vector<std::size_t>> by_task;
  std::vector<ProbeCandidate> probe_train, probe_heldout;
  for (std::size_t i = 0; i < corpus_->size(); ++i) {
    const json m = corpus_->get_meta(i);
    const bool train = m.value("split", std::string("train")) == "train";
    const std::string task = m.value("task", std::string("nav"));
    if (!train) by_task[task].push_back(i);
    if (task == "nav") {
      const json em = m.value("meta", json::object());
      ProbeCandidate pc{i, em.is_object() ? em.value("episode_id", std::string()) : std::string(),
                        em.is_object() ? em.value("step", 0) : 0};
      (train ? probe_train : probe_heldout).push_back(std::move(pc));
    }
  }
  probe_train_ = select_probe_states(probe_train, cfg_.eval.nav_probe_states);
  probe_heldout_ = select_probe_states(probe_heldout, cfg_.eval.nav_probe_states);
  for (std::size_t k = 0; heldout_.size() < static_cast<std::size_t>(cfg_.eval_examples); ++k) {
    bool any = false;
    for (auto& [t, v] : by_task)
      if (k < v.size() && heldout_.size() < static_cast<std::size_t>(cfg_.eval_examples)) {
        heldout_.push_back(v[k]);
        any = true;
      }
    if (!any) break;
  }
}

void Trainer::prepare_model() {
  const std::string src = resumed_ ? opt_.resume : cfg_.init;
  if (!src.empty()) {
    tok_ = std::make_unique<model::Tokenizer>(model::Tokenizer::load(src + "/tokenizer.json"));
    model_ = std::make_unique<model::Bagel>(model::Bagel::load(src));
    if (!resumed_ && (cfg_.grow.llm_layers > 0 || cfg_.grow.vit_layers > 0)) {
      const int llm = cfg_.grow.llm_layers > 0 ? cfg_.grow.llm_layers : model_->cfg.llm.num_hidden_layers;
      const int vit = cfg_.grow.vit_layers > 0 ? cfg_.grow.vit_layers : model_->cfg.vit.num_hidden_layers;
      log_ << "growing " << src << ": decoder " << model_->cfg.llm.num_hidden_layers << " -> " << llm
           << " layers, ViT " << model_->cfg.vit.num_hidden_layers << " -> " << vit << " layers\n";
      model_ = std::make_unique<model::Bagel>(model::grow_depth(*model_, llm, vit));
    }
    bagel_cfg_ = model_->cfg;
    vae_ = std::make_unique<model::Vae>(bagel_cfg_.vae, cfg_.vae.groups);
    vae_->load(src + "/ae.safetensors");
  } else {
    // Tokenizer: byte-level BPE learnt on the text of the training contexts (prompts included).
    std::vector<std::string> texts;
    tasks::TaskConfig tc = cfg_.task;
    const std::size_t n = std::min<std::size_t>(corpus_->size(), 3000);
    for (std::size_t i = 0; i < n; ++i) {
      const auto ex = corpus_->get(i * corpus_->size() / n);
      tc.map_variant = ex.map.variant;  // the map pixels do not matter for the text
      const auto ctx = data::to_context(ex, tc);
      for (const auto& s : ctx.segments)
        if (s.kind == tasks::SegmentKind::text) texts.push_back(s.text);
    }
    model::BpeTrainerConfig bc;
    bc.vocab_size = cfg_.tokenizer_vocab;
    tok_ = std::make_unique<model::Tokenizer>(model::train_bpe(texts, bc));
    std::ifstream in(cfg_.model_config);
    if (!in) throw std::runtime_error("cannot open model config '" + cfg_.model_config + "'");
    json mj;
    in >> mj;
    mj["llm_config"]["vocab_size"] = tok_->vocab_size();
    mj["special_tokens"] = {{"bos_token_id", tok_->token_to_id("<|im_start|>")},
                            {"eos_token_id", tok_->token_to_id("<|im_end|>")},
                            {"start_of_image", tok_->token_to_id("<|vision_start|>")},
                            {"end_of_image", tok_->token_to_id("<|vision_end|>")}};
    bagel_cfg_ = model::BagelConfig::from_json(mj);
    model_ = std::make_unique<model::Bagel>(bagel_cfg_);
    model_->init_random(cfg_.seed);
    vae_ = std::make_unique<model::Vae>(bagel_cfg_.vae, cfg_.vae.groups);
    if (!cfg_.vae_init.empty()) vae_->load(cfg_.vae_init);
    else vae_->init_random(static_cast<uint32_t>(cfg_.seed));
  }
  task_cfg_ = tasks::task_config_for_model(cfg_.task, bagel_cfg_);
  if (cfg_.ablation.gen_frozen)
    for (int id = 0; id < model_->params.size(); ++id)
      if (is_gen_branch(model_->params.info(id).name)) model_->params.set_trainable(id, false);
  for (int id = 0; id < vae_->params().size(); ++id) vae_->params().set_trainable(id, false);
}

data::Example Trainer::load_item(const ItemRef& r) const {
  if (r.source == 1) {
    if (!dagger_) throw std::logic_error("DAgger item without a DAgger aggregate");
    return dagger_->get(r.index);
  }
  return corpus_->get(r.index);
}

tasks::Context Trainer::context_of(const data::Example& in) const {
  data::Example ex = in;
  if (task_cfg_.map_variant == tasks::MapVariant::blank && ex.map.variant != tasks::MapVariant::blank) {
    // B1: a same-sized blank canvas (the renderer's "unknown" colour), no numbers drawn.
    ex.map.rgb = cv::Mat(ex.map.rgb.size(), CV_8UC3, cv::Scalar(255, 255, 255));
    ex.map.variant = tasks::MapVariant::blank;
    ex.map.drawn_labels.clear();
  }
  if (ex.map.variant != task_cfg_.map_variant)
    throw std::runtime_error("example '" + ex.id + "' has a map drawn '" + tasks::map_variant_name(ex.map.variant) +
                             "' but task.map_variant is '" + tasks::map_variant_name(task_cfg_.map_variant) +
                             "': build the corpus with corpus.build.map_variant = " +
                             tasks::map_variant_name(task_cfg_.map_variant));
  tasks::Context c = data::to_context(ex, task_cfg_, true);
  if (!cfg_.loss.map_loss) {
    // A2: no map supervision; the target map is not part of the sequence at all.
    std::vector<tasks::Segment> keep;
    for (auto& s : c.segments)
      if (s.role != tasks::SegmentRole::target_map) keep.push_back(std::move(s));
    c.segments = std::move(keep);
  }
  return c;
}

void Trainer::write_checkpoint(const std::string& name, const AdamW* opt) {
  auto& d = Dist::get();
  if (d.is_root()) {
    const std::string dir = checkpoint_dir(name);
    std::vector<float> empty;
    const std::vector<float>*m = &empty, *v = &empty;
    if (opt) m = &opt->first_moment(), v = &opt->second_moment();
    else if (carry_ && state_.extra.contains("carry_optimizer_step")) m = &carry_->m, v = &carry_->v;
    else empty.assign(model_->params.total_floats(), 0.f);
    save_checkpoint(dir, state_, *m, *v,
                    [&](const std::string& tmp) {
                      model_->save(tmp);
                      vae_->save(tmp + "/ae.safetensors");
                      tok_->save(tmp + "/tokenizer.json");
                      // What serving and evaluation need to build inputs as training did.
                      write_json_file(tmp + "/task.json", tasks::task_config_to_json(task_cfg_));
                      write_json_file(tmp + "/" + data::kCheckpointCorpusFile,
                                      corpus_->manifest().value("config", json::object()));
                    });
    mark_latest(cfg_.output, dir, name.rfind("step-", 0) == 0 ? cfg_.keep_checkpoints : 1 << 20);
    last_checkpoint_ = dir;
    plot_loss_curve(metrics_->records(), cfg_.output + "/loss.png");
  }
  d.barrier();
  last_checkpoint_ = checkpoint_dir(name);
}

std::string Trainer::run() {
  for (const auto& stage : kStages) {
    const auto& done = state_.stages_done;
    if (std::find(done.begin(), done.end(), stage) != done.end()) continue;
    if (stop_requested()) break;
    if (state_.stage != stage) {
      state_.stage = stage;
      state_.stage_step = 0;
      state_.stream = {};
      state_.optimizer_step = 0;
    }
    if (stage == "vae") run_vae_stage();
    else if (stage == "nav") run_train_stage("nav", cfg_.nav.steps);
    else if (stage == "dagger") run_dagger_stage();
    else run_train_stage("joint", cfg_.joint.steps);
    // interrupted inside the stage (bounded mode or a signal): its checkpoint is written
    if (std::find(done.begin(), done.end(), stage) == done.end()) break;
  }
  if (state_.stages_done.size() == kStages.size()) {
    state_.stage = "done";
    write_checkpoint("final", nullptr);
    if (Dist::get().is_root()) {
      const std::string final_dir = cfg_.output + "/final";
      std::error_code ec;
      fs::remove_all(final_dir, ec);
      fs::create_directories(final_dir, ec);
      for (const char* f : {"config.json", "model.safetensors", "ae.safetensors", "tokenizer.json", "task.json",
                            data::kCheckpointCorpusFile, "trainer_state.json"}) {
        fs::copy_file(checkpoint_dir("final") + "/" + f, final_dir + "/" + f, fs::copy_options::overwrite_existing, ec);
        if (ec) throw std::runtime_error("cannot copy " + std::string(f) + " to '" + final_dir + "': " + ec.message());
      }
      log_ << "final model: " << final_dir << "\n";
    }
  }
  return last_checkpoint_;
}

// ---- stage 0: VAE pretraining -----------------------------------------------------------------------

void Trainer::run_vae_stage() {
  auto& d = Dist::get();
  if (cfg_.vae.steps == 0) {
    state_.stages_done.push_back("vae");
    return;
  }
  const auto t0 = std::chrono::steady_clock::now();
  // Pool of images the VAE will see in the model: maps at map_vae size, views at their VAE sizes.
  std::vector<model::VaeImage> pool;
  auto add = [&](const cv::Mat& rgb, tasks::ImageSize sz) {
    if (rgb.empty()) return;
    cv::Mat r;
    if (rgb.cols != sz.width || rgb.rows != sz.height) cv::resize(rgb, r, {sz.width, sz.height}, 0, 0, cv::INTER_AREA);
    else r = rgb;
    pool.push_back({sz.height, sz.width, tasks::rgb_to_chw(r)});
  };
  const auto order = data::shuffled_indices(corpus_->size(), mix_seed(cfg_.seed, 100));
  for (std::size_t k = 0; k < order.size() && pool.size() < static_cast<std::size_t>(cfg_.vae.images); ++k) {
    const auto ex = corpus_->get(order[k]);
    if (ex.split != "train") continue;
    add(ex.map.rgb, task_cfg_.map_vae);
    add(ex.target_map, task_cfg_.map_vae);
    if (task_cfg_.vae_views) {
      add(ex.current, task_cfg_.current_vae);
      if (!ex.views.empty()) add(ex.views.front().rgb, ex.task == tasks::TaskKind::navigation ? task_cfg_.history_vae
                                                                                               : task_cfg_.scene_vae);
    }
  }
  if (pool.empty()) throw std::runtime_error("vae stage: the corpus has no training images");
  for (int id = 0; id < vae_->params().size(); ++id) vae_->params().set_trainable(id, true);
  model::VaeAdam adam(vae_->params(), cfg_.vae.lr);
  ProgressBar bar(std::cerr, opt_.progress && d.is_root(), progress_tty(), cfg_.log_every);
  bar.start("vae", cfg_.vae.steps, 0);
  double img_window = 0, sec_window = 0;
  for (int step = 0; step < cfg_.vae.steps; ++step) {
    if (g_stop) {
      // A signal: the VAE stage is not resumable mid-way, so nothing is written; it restarts.
      bar.finish();
      log_ << "vae: interrupted at step " << step << " (the stage restarts on the next run)\n";
      return;
    }
    const auto t_step = std::chrono::steady_clock::now();
    vae_->params().zero_grad();
    double sums[3] = {0, 0, 0};
    for (int b = 0; b < cfg_.vae.batch; ++b) {
      const std::size_t pick = mix_seed(mix_seed(cfg_.seed, 200 + step), b) % pool.size();
      if (b % d.world() != d.rank()) continue;
      const auto& img = pool[pick];
      std::mt19937 rng(static_cast<uint32_t>(mix_seed(mix_seed(cfg_.seed, 300 + step), b)));
      const auto eps = model::vae_sample_eps(*vae_, img.H, img.W, rng);
      const auto l = vae_->loss_and_backward(img.chw, img.H, img.W, eps, cfg_.vae.beta, 1.f / cfg_.vae.batch);
      sums[0] += l.total / cfg_.vae.batch;
      sums[1] += l.recon / cfg_.vae.batch;
      sums[2] += l.kl / cfg_.vae.batch;
    }
    d.allreduce_sum(vae_->params().grads().data(), vae_->params().grads().size());
    d.allreduce_sum(sums, 3);
    adam.step();
    const double step_sec = seconds_since(t_step);
    img_window += cfg_.vae.batch;  // images of the step over all ranks
    sec_window += step_sec;
    if (d.is_root()) {
      bar.update(step + 1, {{"loss", sums[0]}, {"recon", sums[1]}, {"kl", sums[2]}},
                 img_window / std::max(1e-9, sec_window), "img/s");
      if ((step + 1) % cfg_.log_every == 0 || step + 1 == cfg_.vae.steps) {
        metrics_->write({{"stage", "vae"}, {"vae_step", step + 1}, {"step", state_.global_step},
                         {"vae_loss", sums[0]}, {"vae_recon", sums[1]}, {"vae_kl", sums[2]},
                         {"images", cfg_.vae.batch}, {"step_seconds", step_sec},
                         {"images_per_s", cfg_.vae.batch / std::max(1e-9, step_sec)},
                         {"seconds", seconds_since(t0)}});
        img_window = sec_window = 0;
      }
    }
  }
  bar.finish();
  for (int id = 0; id < vae_->params().size(); ++id) vae_->params().set_trainable(id, false);
  state_.stages_done.push_back("vae");
  write_checkpoint("stage-vae", nullptr);
  if (d.is_root()) log_ << "vae: " << cfg_.vae.steps << " steps in " << std::fixed << std::setprecision(1)
                        << seconds_since(t0) << " s; frozen\n";
}

// ---- stages 1 and 3: training on a mixture -----------------------------------------------------------

void Trainer::run_train_stage(const std::string& stage, int steps) {
  auto& d = Dist::get();
  if (steps == 0) {
    state_.stages_done.push_back(stage);
    return;
  }
  const int sid = stage_id(stage);
  // Pools: training-split items per task.
  std::map<std::string, std::vector<ItemRef>> pools;
  for (const char* t : {"nav", "qa", "sqa", "ground"}) {
    for (auto i : corpus_->indices_of(tasks::parse_task(t)))
      if (corpus_->get_meta(i).value("split", std::string("train")) == "train") pools[t].push_back({0, i});
  }
  std::map<std::string, double> weights = stage == "nav" ? mixture_weights("C0") : cfg_.ablation.weights;
  if (stage == "joint" && dagger_ && mixture_uses_dagger(cfg_.ablation.mixture))
    add_dagger_pool(pools, weights, dagger_->size(), cfg_.dagger.share);
  MixtureStream stream(pools, weights, mix_seed(cfg_.seed, static_cast<std::uint64_t>(sid)));
  model::AdamWConfig ac;
  ac.lr = cfg_.optim.lr;
  ac.beta1 = cfg_.optim.beta1;
  ac.beta2 = cfg_.optim.beta2;
  ac.eps = cfg_.optim.eps;
  ac.weight_decay = cfg_.optim.weight_decay;
  ac.decay_1d = cfg_.optim.decay_1d;
  AdamW opt(model_->params, ac);
  if (resumed_ && resumed_->state.stage == stage && resumed_->state.stage_step > 0) {
    stream.set_state(resumed_->state.stream);
    opt.set_state(resumed_->state.optimizer_step, std::move(resumed_->exp_avg), std::move(resumed_->exp_avg_sq));
    resumed_.reset();
  } else if (stage == "joint" && cfg_.joint.continue_optimizer) {
    if (!carry_)
      throw std::runtime_error("joint.continue_optimizer: no nav-stage optimiser state to continue (resume from the "
                               "run's stage-nav or stage-dagger checkpoint, or run the nav stage)");
    opt.set_state(carry_->t, std::move(carry_->m), std::move(carry_->v));
    if (d.is_root())
      log_ << "joint: continuing the nav stage's AdamW (t = " << carry_->t << "), peak lr "
           << cfg_.joint.peak_lr(cfg_.optim) << ", warm-up " << cfg_.joint.warmup(cfg_.optim) << " steps\n";
  }
  if (stage == "joint") {
    carry_.reset();
    state_.extra.erase("carry_optimizer_step");
  }
  ProgressBar bar(std::cerr, opt_.progress && d.is_root(), progress_tty(), cfg_.log_every);
  bar.start(stage, steps, state_.stage_step);
  double tok_window = 0, sec_window = 0;
  while (state_.stage_step < steps) {
    const StepStats s = train_step(stream, sid, state_.stage_step, steps, opt);
    ++state_.stage_step;
    ++state_.global_step;
    ++steps_this_run_;
    state_.stream = stream.state();
    state_.optimizer_step = opt.steps();
    tok_window += s.tokens;
    sec_window += s.seconds;
    if (d.is_root()) {
      bar.update(state_.stage_step, {{"loss", s.loss}, {"ce", s.ce}, {"map", s.mse}},
                 tok_window / std::max(1e-9, sec_window), "tok/s");
      if (state_.stage_step % cfg_.log_every == 0 || state_.stage_step == steps) {
        metrics_->write({{"stage", stage}, {"stage_step", state_.stage_step}, {"step", state_.global_step},
                         {"lr", opt.config().lr}, {"loss", s.loss}, {"ce", s.ce}, {"mse", s.mse},
                         {"grad_norm", s.grad_norm}, {"tokens", s.tokens}, {"examples", s.examples},
                         {"seconds", s.seconds}, {"tokens_per_s", s.tokens / std::max(1e-9, s.seconds)},
                         {"examples_per_s", s.examples / std::max(1e-9, s.seconds)}});
        tok_window = sec_window = 0;
      }
    }
    const bool last = state_.stage_step == steps;
    if ((cfg_.eval_every > 0 && state_.stage_step % cfg_.eval_every == 0) || last) {
      if (d.is_root()) evaluate_and_log(stage, bar);
      d.barrier();
    }
    if (last) {
      state_.stages_done.push_back(stage);
      if (stage == "nav" && cfg_.joint.continue_optimizer) {
        // Kept for the joint stage, and in stage-nav / stage-dagger for a resume between them.
        carry_ = OptimCarry{opt.steps(), opt.first_moment(), opt.second_moment()};
        state_.extra["carry_optimizer_step"] = opt.steps();
      }
      write_checkpoint("stage-" + stage, &opt);
      if (cfg_.eval.closed_loop_episodes > 0) {
        if (d.is_root()) {
          bar.finish();
          closed_loop_eval(stage, checkpoint_dir("stage-" + stage));
        }
        d.barrier();
      }
    } else if (state_.stage_step % cfg_.checkpoint_every == 0 || stop_requested()) {
      std::ostringstream name;
      name << "step-" << std::setw(7) << std::setfill('0') << state_.global_step;
      write_checkpoint(name.str(), &opt);
    }
    if (stop_requested()) break;
  }
  bar.finish();
}

StepStats Trainer::train_step(MixtureStream& stream, int sid, int stage_step, int total_steps, AdamW& opt) {
  auto& d = Dist::get();
  const auto t0 = std::chrono::steady_clock::now();
  const int M = cfg_.batch.accum * d.world();
  const bool joint = kStages[static_cast<std::size_t>(sid)] == "joint";
  const float peak = joint ? cfg_.joint.peak_lr(cfg_.optim) : cfg_.optim.lr;
  const int warmup = joint ? cfg_.joint.warmup(cfg_.optim) : cfg_.optim.warmup_steps;
  opt.config().lr = lr_at(stage_step, total_steps, peak, warmup, cfg_.optim.min_lr_ratio);
  model_->params.zero_grad();
  tasks::ModelInputs inputs{&bagel_cfg_, tok_.get(), vae_.get()};
  model::LossConfig lc{cfg_.loss.lambda_ce / static_cast<float>(M), cfg_.loss.lambda_map / static_cast<float>(M)};
  // sums: loss, ce, mse, tokens, examples, ce_tokens, mse_tokens, micro-batches with CE, with MSE
  double sums[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
  std::optional<std::pair<std::uint64_t, tasks::Context>> pending;  // peeked, did not fit
  for (int j = 0; j < M; ++j) {
    std::vector<tasks::Context> ctxs;
    int tokens = 0;
    while (static_cast<int>(ctxs.size()) < cfg_.batch.max_examples) {
      const std::uint64_t pos = stream.state().position;
      tasks::Context c;
      if (pending && pending->first == pos) c = std::move(pending->second);
      else c = context_of(load_item(stream.peek()));
      pending.reset();
      int n = 0;
      for (int k : tasks::segment_token_counts(c, inputs)) n += k;
      if (!ctxs.empty() && tokens + n > cfg_.batch.token_budget) {
        pending.emplace(pos, std::move(c));
        break;
      }
      stream.advance();
      tokens += n;
      ctxs.push_back(std::move(c));
    }
    if (j % d.world() != d.rank()) continue;
    std::vector<const tasks::Context*> ptrs;
    for (const auto& c : ctxs) ptrs.push_back(&c);
    tasks::AdapterOptions ao;
    ao.seed = mix_seed(mix_seed(cfg_.seed, 1000 + static_cast<std::uint64_t>(sid)),
                       static_cast<std::uint64_t>(stage_step) * 4096 + static_cast<std::uint64_t>(j));
    model::PackedBatch pb = tasks::to_packed(
        ptrs, inputs, cfg_.loss.length_reweight == "sqrt" ? model::CeWeighting::LengthReweight : model::CeWeighting::Mean,
        ao);
    if (cfg_.loss.length_reweight == "split") share_ce_weight_per_split(pb, ptrs, inputs);
    model::TrainState& st = step_state_;
    if (!st.dec.arena.planned())
      model_->decoder.plan_activations(st.dec, std::max(static_cast<int>(cfg_.batch.token_budget), pb.seq_len));
    model_->forward_train(pb, st, lc);
    model_->backward_train(st);
    sums[0] += cfg_.loss.lambda_ce * st.out.ce_loss + cfg_.loss.lambda_map * st.out.mse_loss;
    sums[1] += st.out.ce_loss;
    sums[2] += st.out.mse_loss;
    sums[3] += pb.seq_len;
    sums[4] += static_cast<double>(ctxs.size());
    sums[5] += static_cast<double>(pb.ce_indexes.size());
    sums[6] += static_cast<double>(pb.mse_indexes.size());
    sums[7] += pb.ce_indexes.empty() ? 0 : 1;
    sums[8] += pb.mse_indexes.empty() ? 0 : 1;
  }
  d.allreduce_sum(model_->params.grads().data(), model_->params.grads().size());
  d.allreduce_sum(sums, 9);
  StepStats s;
  s.grad_norm = model::clip_grad_norm(model_->params, cfg_.optim.grad_clip);
  opt.step(model_->params);
  s.loss = sums[0] / M;
  s.ce = sums[7] > 0 ? sums[1] / sums[7] : 0;
  s.mse = sums[8] > 0 ? sums[2] / sums[8] : 0;
  s.tokens = sums[3];
  s.examples = sums[4];
  s.ce_tokens = sums[5];
  s.mse_tokens = sums[6];
  double sec = seconds_since(t0);
  d.allreduce_sum(&sec, 1);
  s.seconds = sec / d.world();
  return s;
}

// ---- stage 2: DAgger -----------------------------------------------------------------------------------

void Trainer::run_dagger_stage() {
  auto& d = Dist::get();
  if (cfg_.dagger.episodes == 0 || !mixture_uses_dagger(cfg_.ablation.mixture)) {
    state_.stages_done.push_back("dagger");
    return;
  }
  const std::string dir = cfg_.output + "/dagger";
  if (d.is_root()) {
    const auto t0 = std::chrono::steady_clock::now();
    const DaggerReport r = run_dagger(cfg_, *model_, *vae_, *tok_, task_cfg_, dir, log_);
    log_ << "dagger: " << r.episodes << " episodes, " << r.steps << " policy steps, " << r.errors
         << " relabelled, " << r.successes << " reached the goal, " << std::fixed << std::setprecision(1)
         << seconds_since(t0) << " s\n";
    metrics_->write({{"stage", "dagger"}, {"step", state_.global_step}, {"dagger_episodes", r.episodes},
                     {"dagger_steps", r.steps}, {"dagger_errors", r.errors}, {"dagger_successes", r.successes},
                     {"dagger_examples", r.examples}, {"seconds", seconds_since(t0)}});
  }
  d.barrier();
  dagger_ = std::make_unique<data::Dataset>(dir);
  state_.extra["dagger_dir"] = dir;
  state_.stages_done.push_back("dagger");
  write_checkpoint("stage-dagger", nullptr);
}

}  // namespace insightmap::train
