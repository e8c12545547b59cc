#include "insightmap/tasks/packed_adapter.hpp"

#include "insightmap/model/bagel.hpp"
#include "insightmap/model/inference.hpp"
#include "insightmap/model/losses.hpp"
#include "insightmap/model/patchify.hpp"

#include <opencv2/core.hpp>

#include <stdexcept>
#include <string>

namespace insightmap::tasks {

namespace {

std::string seg_name(std::size_t i, const Segment& s) {
  return "segment " + std::to_string(i) + " (" + segment_role_name(s.role) + ")";
}

void check_inputs(const ModelInputs& in) {
  if (in.config == nullptr) throw std::invalid_argument("ModelInputs::config is null");
  if (in.tokenizer == nullptr) throw std::invalid_argument("ModelInputs::tokenizer is null");
  const auto& t = in.config->tokens;
  const struct {
    const char* spelling;
    int id;
  } specials[] = {{"<|im_start|>", t.bos}, {"<|im_end|>", t.eos}, {"<|vision_start|>", t.start_of_image},
                  {"<|vision_end|>", t.end_of_image}};
  for (const auto& s : specials) {
    const int got = in.tokenizer->token_to_id(s.spelling);
    if (got != s.id) {
      throw std::invalid_argument(std::string("tokenizer id of ") + s.spelling + " is " + std::to_string(got) +
                                  " but the model config says " + std::to_string(s.id));
    }
  }
}

void check_image(std::size_t i, const Segment& s, int multiple, int max_grid, const char* table) {
  if (s.image.empty() || s.image.type() != CV_8UC3) {
    throw std::invalid_argument(seg_name(i, s) + ": image is empty or not CV_8UC3");
  }
  if (s.image.cols % multiple != 0 || s.image.rows % multiple != 0) {
    throw std::invalid_argument(seg_name(i, s) + ": image " + std::to_string(s.image.cols) + "x" +
                                std::to_string(s.image.rows) + " is not a multiple of " + std::to_string(multiple));
  }
  if (s.image.cols / multiple > max_grid || s.image.rows / multiple > max_grid) {
    throw std::invalid_argument(seg_name(i, s) + ": image " + std::to_string(s.image.cols) + "x" +
                                std::to_string(s.image.rows) + " needs a grid larger than " + table + " = " +
                                std::to_string(max_grid));
  }
}

std::vector<int> text_ids(const Segment& s, const ModelInputs& in) {
  const std::vector<int32_t> ids = in.tokenizer->encode(s.text);
  return std::vector<int>(ids.begin(), ids.end());
}

model::Mat vit_patches(std::size_t i, const Segment& s, const model::BagelConfig& cfg) {
  const int ps = cfg.vit.patch_size;
  check_image(i, s, ps, cfg.vit_max_num_patch_per_side, "vit_max_num_patch_per_side");
  return model::patchify_image(rgb_to_chw(s.image), 3, s.image.rows, s.image.cols, ps);
}

// x0 latent tokens (gh*gw, p*p*Z) of a VAE segment.
model::Mat vae_tokens(std::size_t i, const Segment& s, const ModelInputs& in, bool posterior_mean,
                      std::mt19937_64& rng) {
  const model::BagelConfig& cfg = *in.config;
  if (in.vae == nullptr) throw std::invalid_argument(seg_name(i, s) + ": VAE image but ModelInputs::vae is null");
  check_image(i, s, cfg.latent_downsample(), cfg.max_latent_size, "max_latent_size");
  const int ds = in.vae->downsample();
  const int Z = in.vae->config().z_channels;
  const int h = s.image.rows / ds, w = s.image.cols / ds;
  std::vector<float> eps(static_cast<std::size_t>(Z) * h * w, 0.0f);
  if (!posterior_mean) {
    std::normal_distribution<float> n01(0.0f, 1.0f);
    for (float& e : eps) e = n01(rng);
  }
  const model::VaeEncoding enc = in.vae->encode(rgb_to_chw(s.image), s.image.rows, s.image.cols, eps);
  return model::pack_latent(enc.latent, Z, enc.h, enc.w, cfg.latent_patch_size);
}

}  // namespace

TaskConfig task_config_for_model(TaskConfig base, const model::BagelConfig& cfg) {
  base.vit_patch = cfg.vit.patch_size;
  base.vae_stride = cfg.latent_downsample();
  base.validate();
  const struct {
    const char* name;
    ImageSize size;
    bool vit;
  } sizes[] = {{"current_vit", base.current_vit, true}, {"history_vit", base.history_vit, true},
               {"scene_vit", base.scene_vit, true},     {"map_vit", base.map_vit, true},
               {"current_vae", base.current_vae, false}, {"history_vae", base.history_vae, false},
               {"scene_vae", base.scene_vae, false},     {"map_vae", base.map_vae, false}};
  for (const auto& s : sizes) {
    const int stride = s.vit ? base.vit_patch : base.vae_stride;
    const int limit = s.vit ? cfg.vit_max_num_patch_per_side : cfg.max_latent_size;
    if (s.size.width / stride > limit || s.size.height / stride > limit) {
      throw std::invalid_argument(std::string("TaskConfig::") + s.name + " = " + std::to_string(s.size.width) + "x" +
                                  std::to_string(s.size.height) + " needs a " + std::to_string(s.size.width / stride) +
                                  "x" + std::to_string(s.size.height / stride) + " grid; the model's " +
                                  (s.vit ? "vit_max_num_patch_per_side" : "max_latent_size") + " is " +
                                  std::to_string(limit));
    }
  }
  return base;
}

std::vector<float> rgb_to_chw(const cv::Mat& rgb) {
  if (rgb.empty() || rgb.type() != CV_8UC3) throw std::invalid_argument("rgb_to_chw: image is empty or not CV_8UC3");
  const int H = rgb.rows, W = rgb.cols;
  std::vector<float> chw(static_cast<std::size_t>(3) * H * W);
  for (int r = 0; r < H; ++r) {
    const auto* row = rgb.ptr<cv::Vec3b>(r);
    for (int c = 0; c < W; ++c) {
      for (int ch = 0; ch < 3; ++ch) {
        chw[(static_cast<std::size_t>(ch) * H + r) * W + c] = static_cast<float>(row[c][ch]) / 127.5f - 1.0f;
      }
    }
  }
  return chw;
}

std::vector<int> segment_token_counts(const Context& c, const ModelInputs& in) {
  check_inputs(in);
  const model::BagelConfig& cfg = *in.config;
  std::vector<int> out;
  for (std::size_t i = 0; i < c.segments.size(); ++i) {
    const Segment& s = c.segments[i];
    switch (s.kind) {
      case SegmentKind::text: out.push_back(static_cast<int>(in.tokenizer->encode(s.text).size()) + 2); break;
      case SegmentKind::vit_image: {
        const int ps = cfg.vit.patch_size;
        check_image(i, s, ps, cfg.vit_max_num_patch_per_side, "vit_max_num_patch_per_side");
        out.push_back((s.image.rows / ps) * (s.image.cols / ps) + 2);
        break;
      }
      case SegmentKind::vae_image: {
        const int ds = cfg.latent_downsample();
        check_image(i, s, ds, cfg.max_latent_size, "max_latent_size");
        out.push_back((s.image.rows / ds) * (s.image.cols / ds) + 2);
        break;
      }
    }
  }
  return out;
}

model::Sample to_sample(const Context& c, const ModelInputs& in, const AdapterOptions& options) {
  check_inputs(in);
  const model::BagelConfig& cfg = *in.config;
  std::mt19937_64 rng(options.seed);
  model::Sample sample;
  sample.reserve(c.segments.size());
  for (std::size_t i = 0; i < c.segments.size(); ++i) {
    const Segment& s = c.segments[i];
    switch (s.kind) {
      case SegmentKind::text: sample.push_back(model::Split::text(text_ids(s, in), s.loss)); break;
      case SegmentKind::vit_image: {
        const int ps = cfg.vit.patch_size;
        sample.push_back(model::Split::vit(vit_patches(i, s, cfg), s.image.rows / ps, s.image.cols / ps));
        break;
      }
      case SegmentKind::vae_image: {
        const int ds = cfg.latent_downsample();
        const int gh = s.image.rows / ds, gw = s.image.cols / ds;
        model::Mat x0 = vae_tokens(i, s, in, options.posterior_mean, rng);
        if (!s.loss) {
          sample.push_back(model::Split::vae_clean(std::move(x0), gh, gw));
          break;
        }
        model::Mat noise(x0.rows(), x0.cols());
        std::normal_distribution<float> n01(0.0f, 1.0f);
        for (Eigen::Index k = 0; k < noise.size(); ++k) noise.data()[k] = n01(rng);
        // sigmoid(N(0,1)) is in (0, 1) mathematically but can round to 0 in float for z < -88;
        // a noised split needs t > 0.
        const float t = std::max(model::sample_flow_timestep(rng, cfg.timestep_shift), 1e-6f);
        sample.push_back(model::Split::vae_noised(std::move(x0), std::move(noise), t, gh, gw));
        break;
      }
    }
  }
  return sample;
}

model::PackedBatch to_packed(const std::vector<const Context*>& contexts, const ModelInputs& in,
                             model::CeWeighting weighting, const AdapterOptions& options) {
  std::vector<model::Sample> samples;
  samples.reserve(contexts.size());
  for (std::size_t i = 0; i < contexts.size(); ++i) {
    if (contexts[i] == nullptr) throw std::invalid_argument("to_packed: context " + std::to_string(i) + " is null");
    AdapterOptions o = options;
    o.seed = options.seed + i;
    samples.push_back(to_sample(*contexts[i], in, o));
  }
  model::PackedBatch b = model::pack(samples, *in.config, weighting);
  // pack() emits CE tokens in sequence order: per loss text split, its ids + <|im_end|>.
  std::size_t k = 0;
  for (std::size_t ci = 0; ci < contexts.size(); ++ci) {
    for (std::size_t si = 0; si < contexts[ci]->segments.size(); ++si) {
      const Segment& s = contexts[ci]->segments[si];
      if (s.kind != SegmentKind::text || !s.loss) continue;
      const std::size_t n = samples[ci][si].text_ids.size() + 1;
      for (std::size_t j = 0; j < n && k < b.ce_weights.size(); ++j, ++k) b.ce_weights[k] *= s.weight;
    }
  }
  if (k != b.ce_weights.size()) {
    throw std::logic_error("to_packed: " + std::to_string(k) + " CE weights assigned, pack() made " +
                           std::to_string(b.ce_weights.size()));
  }
  return b;
}

void prefill_segments(const model::Bagel& m, model::KvCache& cache, const Context& c, std::size_t begin,
                      std::size_t end, const ModelInputs& in, const AdapterOptions& options) {
  check_inputs(in);
  if (begin > end || end > c.segments.size()) {
    throw std::invalid_argument("prefill_segments: range [" + std::to_string(begin) + ", " + std::to_string(end) +
                                ") outside 0.." + std::to_string(c.segments.size()));
  }
  const model::BagelConfig& cfg = *in.config;
  std::mt19937_64 rng(options.seed);
  // One packed forward for the whole range (model::prefill_packed): the same cache as prefilling
  // segment by segment, at one GEMM per weight instead of one per segment.
  std::vector<model::PrefillPiece> pieces;
  pieces.reserve(end - begin);
  for (std::size_t i = begin; i < end; ++i) {
    const Segment& s = c.segments[i];
    switch (s.kind) {
      case SegmentKind::text: pieces.push_back(model::PrefillPiece::text(model::wrap_text(m, text_ids(s, in)))); break;
      case SegmentKind::vit_image:
        pieces.push_back(model::PrefillPiece::vit(
            vit_patches(i, s, cfg),
            model::vit_position_ids(s.image.rows, s.image.cols, cfg.vit.patch_size, cfg.vit_max_num_patch_per_side)));
        break;
      case SegmentKind::vae_image: {
        if (s.loss) throw std::invalid_argument(seg_name(i, s) + " is a noised target; it is never context");
        const int ds = cfg.latent_downsample();
        pieces.push_back(model::PrefillPiece::vae(vae_tokens(i, s, in, options.posterior_mean, rng), s.image.rows / ds,
                                                  s.image.cols / ds));
        break;
      }
    }
  }
  if (!pieces.empty()) model::prefill_packed(m, cache, pieces);
}

}  // namespace insightmap::tasks
