#include "insightmap/model/inference.hpp"

#include "insightmap/model/patchify.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <stdexcept>

namespace insightmap::model {

KvCache make_cache(const Bagel& m, int capacity) { return KvCache(m.cfg.llm, capacity); }

std::vector<int> wrap_text(const Bagel& m, const std::vector<int>& ids) {
  std::vector<int> t;
  t.reserve(ids.size() + 2);
  t.push_back(m.cfg.tokens.bos);
  t.insert(t.end(), ids.begin(), ids.end());
  t.push_back(m.cfg.tokens.eos);
  return t;
}

namespace {

// lm_head(h); `decoding`: from the copy of lm_head decoding reads (Bagel::set_decode_weights).
Mat logits_of(const Bagel& m, const Mat& h, bool decoding = false) {
  Mat lg(h.rows(), m.cfg.llm.vocab_size);
  m.decoder.project(lg, h, m.params, m.lm_head, nullptr, decoding);
  return lg;
}

// A flow query [start, n latent tokens (gen), end] at position c.rope against the cache, not
// committed (its K/V rows stay scratch). Returns the hidden states of the latent tokens (n, H).
Mat flow_query(const Bagel& m, KvCache& c, const Mat& lat) {
  const Eigen::Index n = lat.rows();
  const Eigen::Index N = n + 2;
  Mat x(N, m.cfg.llm.hidden_size);
  // sorted: the und wrappers first, then the gen latents.
  x.row(0) = m.embed(m.cfg.tokens.start_of_image);
  x.row(1) = m.embed(m.cfg.tokens.end_of_image);
  x.bottomRows(n) = lat;
  std::vector<int> chunk_index(static_cast<size_t>(N));
  chunk_index[0] = 0;
  chunk_index[1] = static_cast<int>(N - 1);
  for (Eigen::Index i = 0; i < n; ++i) chunk_index[static_cast<size_t>(2 + i)] = static_cast<int>(1 + i);
  const std::vector<int> pos(static_cast<size_t>(N), c.rope);
  const BoolMat full = BoolMat::Ones(N, N);
  const Mat h = m.decoder.forward_cached(m.params, x, 2, chunk_index, pos, full, c, /*commit=*/false);
  return h.bottomRows(n);
}

}  // namespace

PrefillPiece PrefillPiece::text(std::vector<int> ids) {
  PrefillPiece p;
  p.kind = Kind::text;
  p.ids = std::move(ids);
  return p;
}
PrefillPiece PrefillPiece::vit(Mat patches, std::vector<int> vit_pos_ids) {
  PrefillPiece p;
  p.kind = Kind::vit;
  p.patches = std::move(patches);
  p.vit_pos_ids = std::move(vit_pos_ids);
  return p;
}
PrefillPiece PrefillPiece::vae(Mat x0, int gh, int gw) {
  PrefillPiece p;
  p.kind = Kind::vae;
  p.x0 = std::move(x0);
  p.gh = gh;
  p.gw = gw;
  return p;
}

Mat prefill_packed(const Bagel& m, KvCache& c, const std::vector<PrefillPiece>& pieces) {
  const int H = m.cfg.llm.hidden_size;
  // The ViT once for every ViT piece (block-diagonal attention per image).
  std::vector<int> vit_lens, vit_pos;
  Eigen::Index vit_rows = 0;
  for (const auto& p : pieces) {
    if (p.kind == PrefillPiece::Kind::text && p.ids.empty()) throw std::invalid_argument("prefill_packed: empty text piece");
    if (p.kind == PrefillPiece::Kind::vit) {
      if (p.patches.rows() == 0 || static_cast<Eigen::Index>(p.vit_pos_ids.size()) != p.patches.rows())
        throw std::invalid_argument("prefill_packed: ViT piece with " + std::to_string(p.patches.rows()) +
                                    " patches and " + std::to_string(p.vit_pos_ids.size()) + " position ids");
      vit_lens.push_back(static_cast<int>(p.patches.rows()));
      vit_pos.insert(vit_pos.end(), p.vit_pos_ids.begin(), p.vit_pos_ids.end());
      vit_rows += p.patches.rows();
    }
    if (p.kind == PrefillPiece::Kind::vae && (p.gh < 1 || p.gw < 1 || p.x0.rows() != static_cast<Eigen::Index>(p.gh) * p.gw))
      throw std::invalid_argument("prefill_packed: " + std::to_string(p.x0.rows()) + " latent tokens for a " +
                                  std::to_string(p.gh) + "x" + std::to_string(p.gw) + " grid");
  }
  Mat vit_tok;
  if (vit_rows > 0) {
    Mat all(vit_rows, static_cast<Eigen::Index>(m.cfg.vit.num_channels) * m.cfg.vit.patch_size * m.cfg.vit.patch_size);
    Eigen::Index r = 0;
    for (const auto& p : pieces)
      if (p.kind == PrefillPiece::Kind::vit) {
        if (p.patches.cols() != all.cols())
          throw std::invalid_argument("prefill_packed: ViT patches of " + std::to_string(p.patches.cols()) +
                                      " values, the model's are " + std::to_string(all.cols()));
        all.middleRows(r, p.patches.rows()) = p.patches;
        r += p.patches.rows();
      }
    vit_tok = m.vit_inputs(all, vit_pos, vit_lens);
  }
  // Rows in sequence (chunk) order: inputs, expert, piece, position.
  std::vector<RowVec> rows;
  std::vector<char> gen;
  std::vector<int> piece_of, pos;
  std::vector<char> causal;
  int rope = c.rope;
  Eigen::Index vit_at = 0;
  for (std::size_t k = 0; k < pieces.size(); ++k) {
    const auto& p = pieces[k];
    auto add = [&](const RowVec& x, bool g, int position) {
      rows.push_back(x);
      gen.push_back(g ? 1 : 0);
      piece_of.push_back(static_cast<int>(k));
      pos.push_back(position);
    };
    if (p.kind == PrefillPiece::Kind::text) {
      causal.push_back(1);
      for (int id : p.ids) add(m.embed(id), false, rope++);
      continue;
    }
    causal.push_back(0);
    add(m.embed(m.cfg.tokens.start_of_image), false, rope);
    if (p.kind == PrefillPiece::Kind::vit) {
      for (Eigen::Index i = 0; i < p.patches.rows(); ++i) add(vit_tok.row(vit_at + i), false, rope);
      vit_at += p.patches.rows();
    } else {
      const Mat lat = m.latent_inputs(p.x0, std::vector<float>(static_cast<size_t>(p.x0.rows()), 0.f),
                                      latent_position_ids(p.gh, p.gw, m.cfg.max_latent_size));
      for (Eigen::Index i = 0; i < lat.rows(); ++i) add(lat.row(i), true, rope);
    }
    add(m.embed(m.cfg.tokens.end_of_image), false, rope);
    rope += 1;
  }
  const Eigen::Index n = static_cast<Eigen::Index>(rows.size());
  if (n == 0) return Mat(0, H);
  // Sorted by expert (und rows first, each in sequence order), as the decoder wants.
  std::vector<int> chunk_index;
  chunk_index.reserve(static_cast<size_t>(n));
  for (int want = 0; want < 2; ++want)
    for (Eigen::Index i = 0; i < n; ++i)
      if (gen[static_cast<size_t>(i)] == want) chunk_index.push_back(static_cast<int>(i));
  int n_und = 0;
  for (char g : gen) n_und += g ? 0 : 1;
  Mat x(n, H);
  std::vector<int> spos(static_cast<size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto ci = static_cast<size_t>(chunk_index[static_cast<size_t>(i)]);
    x.row(i) = rows[ci];
    spos[static_cast<size_t>(i)] = pos[ci];
  }
  BoolMat allowed(n, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const int pi = piece_of[static_cast<size_t>(i)];
    for (Eigen::Index j = 0; j < n; ++j) {
      const int pj = piece_of[static_cast<size_t>(j)];
      allowed(i, j) = pj < pi || (pj == pi && (!causal[static_cast<size_t>(pi)] || j <= i));
    }
  }
  const Mat h = m.decoder.forward_cached(m.params, x, n_und, chunk_index, spos, allowed, c, true);
  c.rope = rope;
  Mat out(n, H);
  for (Eigen::Index i = 0; i < n; ++i) out.row(chunk_index[static_cast<size_t>(i)]) = h.row(i);
  return out;
}

Mat prefill_text(const Bagel& m, KvCache& c, const std::vector<int>& ids) {
  if (ids.empty()) throw std::invalid_argument("prefill_text: empty chunk");
  return logits_of(m, prefill_packed(m, c, {PrefillPiece::text(ids)}));
}

void prefill_vit(const Bagel& m, KvCache& c, const Mat& patches, const std::vector<int>& vit_pos_ids) {
  prefill_packed(m, c, {PrefillPiece::vit(patches, vit_pos_ids)});
}

void prefill_vae(const Bagel& m, KvCache& c, const Mat& x0, int gh, int gw) {
  if (x0.rows() != static_cast<Eigen::Index>(gh) * gw)
    throw std::invalid_argument("prefill_vae: " + std::to_string(x0.rows()) + " latent tokens for a " +
                                std::to_string(gh) + "x" + std::to_string(gw) + " grid");
  prefill_packed(m, c, {PrefillPiece::vae(x0, gh, gw)});
}

RowVec decode_step(const Bagel& m, KvCache& c, int token) { return decode_step_batch(m, {&c}, {token}).row(0); }

Mat decode_step_batch(const Bagel& m, const std::vector<KvCache*>& caches, const std::vector<int>& tokens) {
  const Eigen::Index B = static_cast<Eigen::Index>(tokens.size());
  if (caches.size() != tokens.size())
    throw std::invalid_argument("decode_step_batch: " + std::to_string(caches.size()) + " caches for " +
                                std::to_string(tokens.size()) + " tokens");
  for (size_t i = 0; i < caches.size(); ++i)
    for (size_t j = i + 1; j < caches.size(); ++j)
      if (caches[i] == caches[j]) throw std::invalid_argument("decode_step_batch: the same cache appears twice");
  Mat x(B, m.cfg.llm.hidden_size);
  std::vector<int> pos(static_cast<size_t>(B));
  for (Eigen::Index b = 0; b < B; ++b) {
    x.row(b) = m.embed(tokens[static_cast<size_t>(b)]);
    pos[static_cast<size_t>(b)] = caches[static_cast<size_t>(b)]->rope;
  }
  const Mat h = m.decoder.forward_decode_batch(m.params, x, pos, caches);
  for (auto* c : caches) c->rope += 1;
  return logits_of(m, h, /*decoding=*/true);
}

int sample_token(const RowVec& logits, const SamplingOptions& opt, std::mt19937_64& rng) {
  const Eigen::Index V = logits.size();
  if (opt.temperature <= 0.f) {
    Eigen::Index best = 0;
    logits.maxCoeff(&best);  // first maximum, like torch.argmax
    return static_cast<int>(best);
  }
  std::vector<int> idx(static_cast<size_t>(V));
  std::iota(idx.begin(), idx.end(), 0);
  Eigen::Index k = (opt.top_k > 0 && opt.top_k < V) ? opt.top_k : V;
  std::partial_sort(idx.begin(), idx.begin() + k, idx.end(), [&](int a, int b) { return logits[a] > logits[b]; });
  std::vector<double> p(static_cast<size_t>(k));
  const double mx = logits[idx[0]];
  for (Eigen::Index i = 0; i < k; ++i) p[static_cast<size_t>(i)] = std::exp((logits[idx[static_cast<size_t>(i)]] - mx) / opt.temperature);
  std::discrete_distribution<int> d(p.begin(), p.end());
  return idx[static_cast<size_t>(d(rng))];
}

GenerateResult generate_text(const Bagel& m, KvCache& c, const SamplingOptions& opt) {
  if (opt.max_new_tokens <= 0) throw std::invalid_argument("generate_text: max_new_tokens must be > 0");
  std::mt19937_64 rng(opt.seed);
  GenerateResult r;
  r.logits.resize(opt.max_new_tokens, m.cfg.llm.vocab_size);
  int tok = m.cfg.tokens.bos;
  int steps = 0;
  for (; steps < opt.max_new_tokens; ++steps) {
    r.fed.push_back(tok);
    r.positions.push_back(c.rope);
    const RowVec lg = decode_step(m, c, tok);
    r.logits.row(steps) = lg;
    tok = sample_token(lg, opt, rng);
    r.ids.push_back(tok);
    if (opt.stop_at_eos && tok == m.cfg.tokens.eos) {
      r.hit_eos = true;
      ++steps;
      break;
    }
  }
  r.logits.conservativeResize(steps, Eigen::NoChange);
  return r;
}

Mat flow_velocity(const Bagel& m, KvCache& c, const Mat& x_t, float t, int gh, int gw) {
  if (x_t.rows() != static_cast<Eigen::Index>(gh) * gw)
    throw std::invalid_argument("flow_velocity: " + std::to_string(x_t.rows()) + " latent tokens for a " +
                                std::to_string(gh) + "x" + std::to_string(gw) + " grid");
  const Mat lat = m.latent_inputs(x_t, std::vector<float>(static_cast<size_t>(x_t.rows()), t),
                                  latent_position_ids(gh, gw, m.cfg.max_latent_size));
  const Mat h = flow_query(m, c, lat);
  Mat v(h.rows(), m.cfg.patch_latent_dim());
  ops::linear_forward(v, h, m.params.mat(m.llm2vae_w), m.params.value(m.llm2vae_b));
  return v;
}

std::vector<float> euler_schedule(int n, float shift) {
  if (n < 2) throw std::invalid_argument("euler_schedule: num_timesteps must be >= 2, got " + std::to_string(n));
  std::vector<float> t(static_cast<size_t>(n));
  // torch.linspace(1, 0, n) in float32: step = (end - start) / (n - 1); the first half counts from
  // the start, the second half back from the end.
  const float start = 1.f, end = 0.f;
  const float step = (end - start) / static_cast<float>(n - 1);
  const int halfway = n / 2;
  for (int i = 0; i < n; ++i) {
    const float u = i < halfway ? start + step * static_cast<float>(i) : end - step * static_cast<float>(n - i - 1);
    t[static_cast<size_t>(i)] = shift * u / (1.f + (shift - 1.f) * u);
  }
  return t;
}

Mat apply_cfg(const Mat& v, const Mat* v_text_uncond, const Mat* v_img_uncond, const CfgOptions& o) {
  if (o.text_scale <= 1.f || !v_text_uncond) return v;
  if (o.renorm_type != "global" && o.renorm_type != "channel" && o.renorm_type != "text_channel")
    throw std::invalid_argument("cfg: unknown renorm type '" + o.renorm_type + "'; known: global, channel, text_channel");
  const bool use_img = o.img_scale > 1.f && v_img_uncond;
  Mat v_text = *v_text_uncond + o.text_scale * (v - *v_text_uncond);
  auto per_row_renorm = [&](Mat& target, const Mat& ref) {
    for (Eigen::Index r = 0; r < target.rows(); ++r) {
      const float s = std::clamp(ref.row(r).norm() / (target.row(r).norm() + 1e-8f), o.renorm_min, 1.f);
      target.row(r) *= s;
    }
  };
  if (o.renorm_type == "text_channel") {
    per_row_renorm(v_text, v);
    return use_img ? Mat(*v_img_uncond + o.img_scale * (v_text - *v_img_uncond)) : v_text;
  }
  Mat out = use_img ? Mat(*v_img_uncond + o.img_scale * (v_text - *v_img_uncond)) : v_text;
  if (o.renorm_type == "global") {
    const float s = std::clamp(v.norm() / (out.norm() + 1e-8f), o.renorm_min, 1.f);
    out *= s;
  } else {
    per_row_renorm(out, v);
  }
  return out;
}

Mat generate_image(const Bagel& m, KvCache& cond, KvCache* text_uncond, KvCache* img_uncond, const Mat& init_noise,
                   int gh, int gw, int num_timesteps, float shift, const CfgOptions& cfg, ImageTrace* trace) {
  const std::vector<float> ts = euler_schedule(num_timesteps, shift);
  if (trace) {
    trace->schedule = ts;
    trace->x.clear();
    trace->v.clear();
  }
  Mat x = init_noise;
  for (int i = 0; i + 1 < num_timesteps; ++i) {
    const float t = ts[static_cast<size_t>(i)];
    const float dt = ts[static_cast<size_t>(i)] - ts[static_cast<size_t>(i) + 1];
    Mat v = flow_velocity(m, cond, x, t, gh, gw);
    const bool in_interval = t > cfg.interval_lo && t <= cfg.interval_hi;
    if (in_interval && cfg.text_scale > 1.f && text_uncond) {
      const Mat vt = flow_velocity(m, *text_uncond, x, t, gh, gw);
      Mat vi;
      if (cfg.img_scale > 1.f && img_uncond) vi = flow_velocity(m, *img_uncond, x, t, gh, gw);
      v = apply_cfg(v, &vt, vi.size() ? &vi : nullptr, cfg);
    }
    if (trace) {
      trace->x.push_back(x);
      trace->v.push_back(v);
    }
    x = x - v * dt;
  }
  if (trace) trace->x.push_back(x);
  return x;
}

}  // namespace insightmap::model
