// BagelEngine: the Engine of engine.hpp over a loaded BAGEL checkpoint (see bagel_engine.hpp).
#include "insightmap/server/bagel_engine.hpp"

#include "insightmap/server/sessions.hpp"

#include "insightmap/model/bagel.hpp"
#include "insightmap/model/inference.hpp"
#include "insightmap/model/patchify.hpp"
#include "insightmap/model/tokenizer.hpp"
#include "insightmap/model/vae.hpp"
#include "insightmap/tasks/actions.hpp"
#include "insightmap/tasks/grounding.hpp"
#include "insightmap/tasks/layout.hpp"
#include "insightmap/tasks/packed_adapter.hpp"

#include <nlohmann/json.hpp>
#include <omp.h>
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>

namespace insightmap::server {

namespace fs = std::filesystem;
namespace im = insightmap::model;
namespace it = insightmap::tasks;

namespace {

const it::AdapterOptions kServe{0, true};  // posterior-mean VAE latents: deterministic serving

std::string require_file(const fs::path& dir, const char* name) {
  const fs::path p = dir / name;
  if (!fs::is_regular_file(p))
    throw std::runtime_error("checkpoint '" + dir.string() + "' has no " + name);
  return p.string();
}

nlohmann::json read_json(const fs::path& p) {
  std::ifstream in(p);
  if (!in) throw std::runtime_error("cannot read " + p.string());
  try {
    return nlohmann::json::parse(in);
  } catch (const std::exception& e) {
    throw std::runtime_error(p.string() + ": " + e.what());
  }
}

// Every image size shrunk (to a multiple of its stride) until it fits the model's tables.
it::TaskConfig fitted_task_config(it::TaskConfig c, const im::BagelConfig& cfg) {
  const int ps = cfg.vit.patch_size, ds = cfg.latent_downsample();
  auto fit = [](it::ImageSize& s, int stride, int limit) {
    s.width = std::max(stride, std::min(s.width, limit * stride) / stride * stride);
    s.height = std::max(stride, std::min(s.height, limit * stride) / stride * stride);
  };
  for (auto* s : {&c.current_vit, &c.history_vit, &c.scene_vit, &c.map_vit}) fit(*s, ps, cfg.vit_max_num_patch_per_side);
  for (auto* s : {&c.current_vae, &c.history_vae, &c.scene_vae, &c.map_vae}) fit(*s, ds, cfg.max_latent_size);
  return c;
}

it::LabelledView labelled(const View& v) {
  it::LabelledView l;
  l.rgb = v.rgb;
  l.label = v.label;
  l.position_world = v.T_world_cam.translation();
  l.yaw = v.yaw;
  return l;
}

// The local map a navigation context names: the session-drawn image, said to show exactly the
// history views' labels (the session draws the numbers of the views it hands over) in the
// checkpoint's map variant.
it::MapImage map_image(const cv::Mat& rgb, const std::vector<it::LabelledView>& views, it::MapVariant variant) {
  it::MapImage m;
  m.rgb = rgb;
  m.variant = variant;
  m.drawn_labels = it::drawn_labels(it::map_spec(views, variant));
  return m;
}

cv::Mat chw_to_rgb(const std::vector<float>& chw, int h, int w) {
  cv::Mat out(h, w, CV_8UC3);
  const std::size_t hw = static_cast<std::size_t>(h) * static_cast<std::size_t>(w);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int ch = 0; ch < 3; ++ch) {
        const float v = chw[static_cast<std::size_t>(ch) * hw + static_cast<std::size_t>(y * w + x)];
        out.at<cv::Vec3b>(y, x)[ch] = cv::saturate_cast<uchar>((v + 1.0f) * 127.5f);
      }
  return out;
}

class BagelPrefix final : public PrefixState {
 public:
  BagelPrefix(im::KvCache c, std::size_t n) : cache(std::move(c)), n_(n) {}
  std::size_t tokens() const override { return n_; }
  im::KvCache cache;

 private:
  std::size_t n_;
};

class BagelSequence final : public Sequence {
 public:
  std::size_t context_tokens() const override { return total; }
  std::size_t cached_tokens() const override { return cached; }
  std::size_t prefill_remaining() const override { return total - fed; }
  std::size_t decoded_tokens() const override { return ids.size(); }
  bool finished() const override { return done; }

  it::Context ctx;
  std::vector<int> seg_tokens;  // tokens per segment (wrappers included)
  std::size_t next_seg = 0, total = 0, fed = 0, cached = 0;
  im::KvCache cache;
  std::vector<int> ids;         // generated
  int next_input = 0;           // token the next decode step feeds
  int max_new = 0;
  bool done = false, image_only = false;
};

class BagelEngine final : public Engine {
 public:
  BagelEngine(const std::string& dir, const BagelEngineOptions& o) : options_(o), dir_(dir),
        model_(load_model(dir)), tokenizer_(im::Tokenizer::load(require_file(dir, "tokenizer.json"))),
        vae_(model_.cfg.vae) {
    vae_.load(require_file(dir, "ae.safetensors"));
    model_.set_decode_weights(im::parse_decode_weights(o.decode_weights));
    it::TaskConfig base;
    const fs::path d(dir);
    try {
      if (!o.task_config.empty()) {
        base = it::task_config_from_json(read_json(o.task_config));
      } else if (fs::is_regular_file(d / "task.json")) {
        base = it::task_config_from_json(read_json(d / "task.json"));
      } else if (fs::is_regular_file(d / "trainer_state.json")) {
        const auto st = read_json(d / "trainer_state.json");
        if (st.contains("train_config") && st["train_config"].contains("task"))
          base = it::task_config_from_json(st["train_config"]["task"]);
        trained_ = true;
      }
      task_ = it::task_config_for_model(base, model_.cfg);
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error("checkpoint '" + dir + "': task config: " + e.what());
    }
    if (fs::is_regular_file(d / "trainer_state.json")) trained_ = true;
    inputs_ = {&model_.cfg, &tokenizer_, &vae_};
  }

  ModelSummary summary() const override {
    ModelSummary s;
    s.checkpoint = dir_;
    s.name = fs::path(dir_).filename().string();
    s.hidden_size = model_.cfg.llm.hidden_size;
    s.num_layers = model_.cfg.llm.num_hidden_layers;
    s.vocab_size = model_.cfg.llm.vocab_size;
    s.num_parameters = model_.params.total_floats();
    s.trained = trained_;
    return s;
  }

  std::uint64_t prefix_key(const ModelRequest& r) const override {
    const it::Context c = layout(r);
    return c.prefix_end == 0 ? 0 : it::prefix_hash(c);
  }

  std::shared_ptr<const PrefixState> build_prefix(const ModelRequest& r) override {
    const it::Context c = layout(r);
    im::KvCache cache = im::make_cache(model_, 1024);
    it::prefill_segments(model_, cache, c, 0, c.prefix_end, inputs_, kServe);
    const auto n = static_cast<std::size_t>(cache.len);
    return std::make_shared<BagelPrefix>(std::move(cache), n);
  }

  std::unique_ptr<Sequence> start(const ModelRequest& r, std::shared_ptr<const PrefixState> prefix,
                                  int max_new_tokens) override {
    auto s = std::make_unique<BagelSequence>();
    s->ctx = layout(r);
    s->seg_tokens = it::segment_token_counts(s->ctx, inputs_);
    for (int n : s->seg_tokens) s->total += static_cast<std::size_t>(n);
    if (prefix) {
      const auto& p = dynamic_cast<const BagelPrefix&>(*prefix);
      s->cache = p.cache;  // copy: the cached prefix stays read-only
      s->next_seg = s->ctx.prefix_end;
      s->cached = s->fed = p.tokens();
    } else {
      s->cache = im::make_cache(model_, 1024);
    }
    s->max_new = std::max(1, max_new_tokens);
    s->image_only = r.task == Task::imagine;
    s->done = s->image_only;  // imagine generates the map in finish(), no text
    s->next_input = model_.cfg.tokens.bos;
    return s;
  }

  std::size_t prefill(Sequence& seq, std::size_t budget) override {
    auto& s = static_cast<BagelSequence&>(seq);
    // Whole segments up to the budget (at least one), then one packed forward for all of them.
    std::size_t n = 0, end = s.next_seg;
    while (end < s.ctx.segments.size()) {
      const auto k = static_cast<std::size_t>(s.seg_tokens[end]);
      if (n > 0 && n + k > budget) break;
      ++end;
      n += k;
    }
    it::prefill_segments(model_, s.cache, s.ctx, s.next_seg, end, inputs_, kServe);
    s.next_seg = end;
    s.fed += n;
    if (s.next_seg == s.ctx.segments.size()) s.fed = s.total;
    return n;
  }

  void decode(const std::vector<Sequence*>& batch) override {
    if (batch.empty()) return;
    std::vector<im::KvCache*> caches;
    std::vector<int> tokens;
    for (auto* q : batch) {
      auto& s = static_cast<BagelSequence&>(*q);
      caches.push_back(&s.cache);
      tokens.push_back(s.next_input);
    }
    const im::Mat logits = im::decode_step_batch(model_, caches, tokens);
    for (std::size_t i = 0; i < batch.size(); ++i) {
      auto& s = static_cast<BagelSequence&>(*batch[i]);
      Eigen::Index best = 0;
      logits.row(static_cast<Eigen::Index>(i)).maxCoeff(&best);  // greedy
      const int tok = static_cast<int>(best);
      s.ids.push_back(tok);
      s.next_input = tok;
      if (tok == model_.cfg.tokens.eos || static_cast<int>(s.ids.size()) >= s.max_new) s.done = true;
    }
  }

  void set_threads(int n) override { omp_set_num_threads(std::max(1, n)); }

  ModelResult finish(Sequence& seq, const ModelRequest& r) override {
    auto& s = static_cast<BagelSequence&>(seq);
    ModelResult m;
    if (r.task == Task::imagine) {
      m.text = r.text;
      m.map_rgb = imagine_map(s);
      return m;
    }
    m.text = tokenizer_.decode(std::vector<int32_t>(s.ids.begin(), s.ids.end()), /*skip_special=*/true);
    switch (r.task) {
      case Task::nav: {
        const it::ActionParse p = it::parse_macro_action(m.text, task_.macro);
        if (!p.ok) break;  // action stays 4 (unparsed); the reply carries the raw text
        m.action = static_cast<int>(p.action.type);
        const float steps = static_cast<float>(p.action.steps);
        if (p.action.type == it::Action::move_forward) m.amount = steps * task_.macro.forward_step_m;
        if (p.action.type == it::Action::turn_left || p.action.type == it::Action::turn_right)
          m.amount = steps * task_.macro.turn_step_deg * std::numbers::pi_v<float> / 180.0f;
        break;
      }
      case Task::qa:
      case Task::sqa: m.text = it::answer_from_output(m.text); break;
      case Task::ground: ground(m, r); break;
      case Task::imagine: break;
    }
    return m;
  }

 private:
  static im::Bagel load_model(const std::string& dir) {
    require_file(dir, "config.json");
    require_file(dir, "model.safetensors");
    try {
      return im::Bagel::load(dir);
    } catch (const std::exception& e) {
      throw std::runtime_error("checkpoint '" + dir + "': " + e.what());
    }
  }

  // The ONE place a request becomes a Context: the tasks layouts (std::invalid_argument on bad input).
  it::Context layout(const ModelRequest& r) const {
    if (r.task == Task::nav || r.task == Task::imagine) {
      if (!r.nav) throw std::invalid_argument("navigation request without a session snapshot");
      it::NavigationInput in;
      in.instruction = r.nav->instruction;
      const std::size_t keep = static_cast<std::size_t>(task_.max_history_views);
      const auto& h = r.nav->history;
      for (std::size_t i = h.size() > keep ? h.size() - keep : 0; i < h.size(); ++i) in.history.push_back(labelled(h[i]));
      in.current = r.nav->current_rgb;
      in.map = map_image(r.nav->map_rgb, in.history, task_.map_variant);
      it::Context c = it::layout_navigation(in, std::nullopt, task_);
      if (r.task == Task::imagine) {
        // As the corpus lays out m_{t+1}'s target: the action text right before the noised map.
        it::Segment a;
        a.kind = it::SegmentKind::text;
        a.role = it::SegmentRole::target_text;
        a.text = r.text;
        c.segments.push_back(a);
        c.target_begin = c.segments.size();
      }
      return c;
    }
    // Scenes: the views and maps the shared scene builder made, as the corpus' examples hold them
    // (the layout refuses a map variant other than the checkpoint's, naming both).
    return scene_request_context(r, task_);
  }

  void ground(ModelResult& m, const ModelRequest& r) const {
    // Grounding sees the scene's first ground.views.size() views (labels 1..n, views' prefix).
    const auto& views = r.scene->views;
    const std::size_t shown = std::min(views.size(), r.scene->ground.views.size());
    const it::GroundingParse g = it::parse_grounding(m.text, {static_cast<int>(shown)});
    if (!g.ok) return;  // box_ok stays false: the endpoint answers with the model's text
    std::size_t idx = 0;
    while (idx < shown && views[idx].label != g.box.frame) ++idx;
    if (idx == shown) return;
    m.box_ok = true;
    m.frame_index = static_cast<int>(idx);
    m.box_cam_center = g.box.centre_cam;
    m.box_cam_size = g.box.size_cam;
    const it::WorldBox wb = it::camera_box_to_world(g.box, views[idx].T_world_cam);
    m.box_world.center = 0.5f * (wb.min + wb.max);
    m.box_world.size = wb.max - wb.min;
    if (!r.proposals.empty()) {
      // Refinement: the proposal whose centre is nearest the model's box.
      float best = std::numeric_limits<float>::infinity();
      for (std::size_t i = 0; i < r.proposals.size(); ++i) {
        const float d = (r.proposals[i].center - m.box_world.center).norm();
        if (d < best) {
          best = d;
          m.proposal_index = static_cast<int>(i);
        }
      }
      m.refined = true;
      m.refined_world = r.proposals[static_cast<std::size_t>(m.proposal_index)];
    }
    if (r.want_map) m.map_rgb = r.scene->ground.map.rgb.clone();
  }

  // m_{t+1}: flow from noise at the map_vae size conditioned on the whole context, VAE-decoded.
  cv::Mat imagine_map(BagelSequence& s) {
    const int ds = model_.cfg.latent_downsample(), p = model_.cfg.latent_patch_size, Z = model_.cfg.vae.z_channels;
    const int gh = task_.map_vae.height / ds, gw = task_.map_vae.width / ds;
    std::mt19937_64 rng(options_.seed);
    std::normal_distribution<float> nd;
    im::Mat noise(gh * gw, model_.cfg.patch_latent_dim());
    for (Eigen::Index i = 0; i < noise.size(); ++i) noise.data()[i] = nd(rng);
    const im::Mat x0 = im::generate_image(model_, s.cache, nullptr, nullptr, noise, gh, gw, options_.flow_steps,
                                          model_.cfg.timestep_shift);
    const std::vector<float> latent = im::unpack_latent(x0, Z, gh * p, gw * p, p);
    const std::vector<float> img = vae_.decode(latent, gh * p, gw * p);
    return chw_to_rgb(img, task_.map_vae.height, task_.map_vae.width);
  }

  BagelEngineOptions options_;
  std::string dir_;
  im::Bagel model_;
  im::Tokenizer tokenizer_;
  im::Vae vae_;
  it::TaskConfig task_;
  it::ModelInputs inputs_;
  bool trained_ = false;
};

}  // namespace

std::unique_ptr<Engine> make_bagel_engine(const std::string& checkpoint_dir, const BagelEngineOptions& options) {
  return std::make_unique<BagelEngine>(checkpoint_dir, options);
}

void write_random_checkpoint(const std::string& model_config_json, const std::string& dir, std::uint64_t seed) {
  im::BagelConfig cfg;
  try {
    cfg = im::BagelConfig::load(model_config_json);
  } catch (const std::exception& e) {
    throw std::runtime_error("--random-init '" + model_config_json + "': " + e.what());
  }
  fs::create_directories(dir);
  im::Bagel b(cfg);
  b.init_random(seed);
  b.save(dir);
  im::Vae vae(cfg.vae);
  vae.init_random(static_cast<std::uint32_t>(seed + 1));
  vae.save((fs::path(dir) / "ae.safetensors").string());
  // The prompt vocabulary of every task, so the random model's tokenizer spells prompts compactly.
  std::vector<std::string> texts = {it::prompts::kInstruction, it::prompts::kLocation, it::prompts::kCurrent,
                                    it::prompts::kMap, it::prompts::kNavQuestion, it::prompts::kSceneIntro,
                                    it::prompts::kSceneMap, it::prompts::kQuestion, it::prompts::kSituation,
                                    it::prompts::kAnswerHint, it::prompts::kGround, it::prompts::kGroundHint};
  for (int k = 1; k <= 3; ++k) {
    texts.push_back(it::format_macro_action({it::Action::move_forward, k}));
    texts.push_back(it::format_macro_action({it::Action::turn_left, k}));
    texts.push_back(it::format_macro_action({it::Action::turn_right, k}));
  }
  texts.push_back(it::format_macro_action({it::Action::stop, 1}));
  texts.push_back("[1, 0.12, -0.30, 2.05, 0.40, 0.55, 0.60]");
  im::BpeTrainerConfig bc;
  bc.vocab_size = cfg.llm.vocab_size;
  bc.special_tokens = {"<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>"};
  im::train_bpe(texts, bc).save((fs::path(dir) / "tokenizer.json").string());
  const fs::path task = fs::path(dir) / "task.json", tmp = fs::path(dir) / "task.json.tmp";
  {
    std::ofstream out(tmp);
    out << it::task_config_to_json(fitted_task_config(it::TaskConfig{}, cfg)).dump(1) << "\n";
    if (!out) throw std::runtime_error("cannot write " + tmp.string());
  }
  fs::rename(tmp, task);
}

}  // namespace insightmap::server
