#include "insightmap/model/bagel.hpp"

#include "insightmap/model/manifest.hpp"
#include "insightmap/model/sincos.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <stdexcept>
#include <unordered_map>

namespace insightmap::model {

namespace fs = std::filesystem;

// ---- losses.hpp helpers -----------------------------------------------------------------------------

float shift_timestep(float t, float shift) { return shift * t / (1.f + (shift - 1.f) * t); }

float sample_flow_timestep(std::mt19937_64& rng, float shift) {
  std::normal_distribution<float> n(0.f, 1.f);
  const float s = 1.f / (1.f + std::exp(-n(rng)));
  return shift_timestep(s, shift);
}

Mat flow_interpolate(const Mat& x0, const Mat& noise, const std::vector<float>& t) {
  if (noise.rows() != x0.rows() || noise.cols() != x0.cols() || static_cast<Eigen::Index>(t.size()) != x0.rows())
    throw std::invalid_argument("flow_interpolate: x0, noise and t disagree in size");
  Mat xt(x0.rows(), x0.cols());
  for (Eigen::Index r = 0; r < x0.rows(); ++r) {
    const float tr = t[static_cast<size_t>(r)];
    xt.row(r) = (1.f - tr) * x0.row(r) + tr * noise.row(r);
  }
  return xt;
}

// ---- construction -----------------------------------------------------------------------------------

Bagel::Bagel(const BagelConfig& c) : cfg(c) {
  const int64_t H = c.llm.hidden_size, V = c.llm.vocab_size, D = c.patch_latent_dim();
  embed_tokens = params.declare("language_model.model.embed_tokens.weight", {V, H}, !c.llm.freeze_und);
  decoder.declare(params, c.llm);
  lm_head = params.declare("language_model.lm_head.weight", {V, H}, !c.llm.freeze_und);
  time_embedder.declare(params, c);
  vae2llm_w = params.declare("vae2llm.weight", {H, D});
  vae2llm_b = params.declare("vae2llm.bias", {H});
  llm2vae_w = params.declare("llm2vae.weight", {D, H});
  llm2vae_b = params.declare("llm2vae.bias", {D});
  latent_pos = params.declare("latent_pos_embed.pos_embed",
                              {static_cast<int64_t>(c.max_latent_size) * c.max_latent_size, H}, false);
  vit.declare(params, c);
  params.finalize();
  params.mat(latent_pos) = sincos_2d_table(c.llm.hidden_size, c.max_latent_size);
  params.mat(vit.vit_pos) = sincos_2d_table(c.llm.hidden_size, c.vit_max_num_patch_per_side);
}

void Bagel::init_random(uint64_t seed, float std, float norm_std) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> n(0.f, 1.f);
  for (int id = 0; id < params.size(); ++id) {
    const auto& inf = params.info(id);
    if (!inf.trainable && (id == latent_pos || id == vit.vit_pos)) continue;
    float* v = params.value(id);
    const bool is_norm = inf.shape.size() == 1 && inf.name.find("norm") != std::string::npos &&
                         inf.name.find(".weight") != std::string::npos;
    for (size_t i = 0; i < inf.size; ++i) v[i] = is_norm ? 1.f + norm_std * n(rng) : std * n(rng);
  }
}

void Bagel::load_weights(const std::string& path) {
  auto f = SafetensorsFile::open(path);
  try {
    params.load(f, /*strict=*/true);
  } catch (const std::exception& e) {
    throw std::runtime_error("loading " + path + ": " + e.what());
  }
}

Bagel Bagel::load(const std::string& dir) {
  // A trained checkpoint's files must match its manifest before anything is read (insightmapd's
  // start-up and REQ_RELOAD, training init, evaluation); a served checkpoint ships no optimiser.
  try {
    verify_manifest(dir, {"optimizer.safetensors"});
  } catch (const std::runtime_error& e) {
    throw std::runtime_error("checkpoint '" + dir + "': " + e.what());
  }
  Bagel m(BagelConfig::load((fs::path(dir) / "config.json").string()));
  m.load_weights((fs::path(dir) / "model.safetensors").string());
  return m;
}

namespace {
void copy_atomic(const fs::path& from, const fs::path& to) {
  const fs::path tmp = to.string() + ".tmp";
  fs::copy_file(from, tmp, fs::copy_options::overwrite_existing);
  fs::rename(tmp, to);
}
}  // namespace

void Bagel::save(const std::string& dir, const std::string& source_dir) const {
  fs::create_directories(dir);
  const fs::path d(dir);
  {
    const fs::path tmp = d / "config.json.tmp";
    std::ofstream os(tmp);
    if (!os) throw std::runtime_error("cannot write " + tmp.string());
    os << cfg.to_json().dump(1) << "\n";
    os.close();
    if (!os) throw std::runtime_error("short write of " + tmp.string());
    fs::rename(tmp, d / "config.json");
  }
  params.save((d / "model.safetensors").string());
  if (!source_dir.empty() && fs::path(source_dir) != d)
    for (const char* f : {"ae.safetensors", "tokenizer.json"})
      if (fs::exists(fs::path(source_dir) / f)) copy_atomic(fs::path(source_dir) / f, d / f);
}

// ---- inputs -----------------------------------------------------------------------------------------

RowVec Bagel::embed(int token) const {
  if (token < 0 || token >= cfg.llm.vocab_size)
    throw std::invalid_argument("embed: token " + std::to_string(token) + " outside the vocabulary of " +
                                std::to_string(cfg.llm.vocab_size));
  return params.mat(embed_tokens).row(token);
}

Mat Bagel::latent_inputs(const Mat& x, const std::vector<float>& t, const std::vector<int>& pos_ids,
                         TimestepActivations* act) const {
  if (x.cols() != cfg.patch_latent_dim() || static_cast<Eigen::Index>(t.size()) != x.rows() ||
      static_cast<Eigen::Index>(pos_ids.size()) != x.rows())
    throw std::invalid_argument("latent_inputs: x must be (n, " + std::to_string(cfg.patch_latent_dim()) +
                                ") with one t and one position id per row");
  TimestepActivations local;
  Mat out(x.rows(), cfg.llm.hidden_size);
  ops::linear_forward(out, x, params.mat(vae2llm_w), params.value(vae2llm_b));
  out += time_embedder.forward(params, t, act ? *act : local);
  const auto pe = params.mat(latent_pos);
  for (Eigen::Index r = 0; r < x.rows(); ++r) {
    const int p = pos_ids[static_cast<size_t>(r)];
    if (p < 0 || p >= pe.rows())
      throw std::invalid_argument("latent_inputs: position id " + std::to_string(p) + " outside the table of " +
                                  std::to_string(pe.rows()));
    out.row(r) += pe.row(p);
  }
  return out;
}

Mat Bagel::vit_inputs(const Mat& patches, const std::vector<int>& pos_ids, const std::vector<int>& seqlens) const {
  VitActivations act;
  return vit.forward(params, patches, pos_ids, seqlens, act);
}

// ---- training ---------------------------------------------------------------------------------------

float Bagel::forward_train(const PackedBatch& b, TrainState& st, const LossConfig& lc) {
  b.validate(cfg);
  // Reads only, through a const view: a non-const access would mark the values changed and make the
  // decoder pack its weights again (ParamStore::version).
  const ParamStore& ps = params;
  const int L = b.seq_len, H = cfg.llm.hidden_size;
  st.batch = &b;
  // Expert-sorted order: und tokens first, then gen (each in sequence order).
  st.perm.clear();
  std::vector<int> und = b.und_indexes, gen = b.gen_indexes;
  std::sort(und.begin(), und.end());
  std::sort(gen.begin(), gen.end());
  st.perm.insert(st.perm.end(), und.begin(), und.end());
  st.perm.insert(st.perm.end(), gen.begin(), gen.end());
  st.n_und = static_cast<int>(und.size());
  st.inv.assign(static_cast<size_t>(L), 0);
  for (int i = 0; i < L; ++i) st.inv[static_cast<size_t>(st.perm[static_cast<size_t>(i)])] = i;

  Mat x(L, H);
  const auto E = ps.mat(embed_tokens);
  for (size_t i = 0; i < b.text_ids.size(); ++i) x.row(st.inv[static_cast<size_t>(b.text_indexes[i])]) = E.row(b.text_ids[i]);
  if (!b.vit_token_indexes.empty()) {
    const Mat tok = vit.forward(ps, b.vit_patches, b.vit_position_ids, b.vit_seqlens, st.vit);
    for (size_t i = 0; i < b.vit_token_indexes.size(); ++i)
      x.row(st.inv[static_cast<size_t>(b.vit_token_indexes[i])]) = tok.row(static_cast<Eigen::Index>(i));
  }
  if (!b.vae_token_indexes.empty()) {
    st.latent_xt = flow_interpolate(b.latent_clean, b.noise, b.timesteps);
    const Mat lat = latent_inputs(st.latent_xt, b.timesteps, b.latent_position_ids, &st.temb);
    for (size_t i = 0; i < b.vae_token_indexes.size(); ++i)
      x.row(st.inv[static_cast<size_t>(b.vae_token_indexes[i])]) = lat.row(static_cast<Eigen::Index>(i));
  }
  std::vector<int> pos(static_cast<size_t>(L));
  for (int i = 0; i < L; ++i) pos[static_cast<size_t>(i)] = b.position_ids[static_cast<size_t>(st.perm[static_cast<size_t>(i)])];
  const BoolMat full = b.mask();
  st.mask_sorted.resize(L, L);
  for (int i = 0; i < L; ++i)
    for (int j = 0; j < L; ++j)
      st.mask_sorted(i, j) = full(st.perm[static_cast<size_t>(i)], st.perm[static_cast<size_t>(j)]);
  if (st.dec.arena.planned() && st.dec.arena.max_tokens() < L) st.dec = DecoderActivations();
  st.h_sorted = decoder.forward(ps, x, st.n_und, pos, st.mask_sorted, st.dec);

  LossOutputs& o = st.out;
  o.last_hidden.resize(L, H);
  for (int i = 0; i < L; ++i) o.last_hidden.row(st.perm[static_cast<size_t>(i)]) = st.h_sorted.row(i);
  // CE
  const Eigen::Index nce = static_cast<Eigen::Index>(b.ce_indexes.size());
  st.ce_hidden.resize(nce, H);
  for (Eigen::Index i = 0; i < nce; ++i) st.ce_hidden.row(i) = o.last_hidden.row(b.ce_indexes[static_cast<size_t>(i)]);
  o.ce_logits.resize(nce, cfg.llm.vocab_size);
  ops::linear_forward(o.ce_logits, st.ce_hidden, ps.mat(lm_head), nullptr);
  o.ce = ops::cross_entropy_forward(st.ce_probs, o.ce_logits, b.labels);
  // float32 sums then a divide, like torch's ce.sum() / num_tokens for unit weights
  float wsum = 0.f, ce_sum = 0.f;
  for (size_t i = 0; i < o.ce.size(); ++i) {
    const float w = b.ce_weights.empty() ? 1.f : b.ce_weights[i];
    wsum += w;
    ce_sum += w * o.ce[i];
  }
  if (nce > 0 && !(wsum > 0.f)) throw std::invalid_argument("forward_train: CE weights sum to " + std::to_string(wsum));
  o.ce_loss = nce ? ce_sum / wsum : 0.f;
  // MSE
  std::unordered_map<int, int> lat_row;
  for (size_t k = 0; k < b.vae_token_indexes.size(); ++k) lat_row[b.vae_token_indexes[k]] = static_cast<int>(k);
  const Eigen::Index nm = static_cast<Eigen::Index>(b.mse_indexes.size());
  const int D = cfg.patch_latent_dim();
  st.mse_rows.resize(static_cast<size_t>(nm));
  st.mse_hidden.resize(nm, H);
  o.mse_target.resize(nm, D);
  for (Eigen::Index j = 0; j < nm; ++j) {
    const int k = lat_row.at(b.mse_indexes[static_cast<size_t>(j)]);
    st.mse_rows[static_cast<size_t>(j)] = k;
    st.mse_hidden.row(j) = o.last_hidden.row(b.mse_indexes[static_cast<size_t>(j)]);
    o.mse_target.row(j) = b.noise.row(k) - b.latent_clean.row(k);
  }
  o.mse_preds.resize(nm, D);
  ops::linear_forward(o.mse_preds, st.mse_hidden, ps.mat(llm2vae_w), ps.value(llm2vae_b));
  o.mse = ops::mse_forward(o.mse_preds, o.mse_target);
  float mse_sum = 0.f;
  for (float v : o.mse) mse_sum += v;
  o.mse_loss = nm ? mse_sum / static_cast<float>(nm) : 0.f;
  o.total = lc.ce_weight * o.ce_loss + lc.mse_weight * o.mse_loss;
  st.loss_cfg = lc;
  return o.total;
}

void Bagel::backward_train(TrainState& st) {
  if (!st.batch) throw std::logic_error("backward_train without forward_train");
  const PackedBatch& b = *st.batch;
  const int L = b.seq_len, H = cfg.llm.hidden_size;
  const LossOutputs& o = st.out;
  Mat dh_sorted = Mat::Zero(L, H);
  auto trainable = [&](ParamId id) { return params.info(id).trainable; };
  // CE: d total / d logits_i = ce_weight * w_i / sum(w) * (p - onehot)
  const Eigen::Index nce = o.ce_logits.rows();
  if (nce) {
    float wsum = 0.f;
    std::vector<float> coef(static_cast<size_t>(nce));
    for (Eigen::Index i = 0; i < nce; ++i) wsum += b.ce_weights.empty() ? 1.f : b.ce_weights[static_cast<size_t>(i)];
    for (Eigen::Index i = 0; i < nce; ++i)
      coef[static_cast<size_t>(i)] =
          st.loss_cfg.ce_weight * (b.ce_weights.empty() ? 1.f : b.ce_weights[static_cast<size_t>(i)]) / wsum;
    Mat dlogits(nce, cfg.llm.vocab_size);
    ops::cross_entropy_backward(dlogits, st.ce_probs, b.labels, coef);
    if (trainable(lm_head)) ops::linear_backward_weights(params.grad_mat(lm_head), nullptr, dlogits, st.ce_hidden);
    Mat dhc = Mat::Zero(nce, H);
    ops::linear_backward_input(dhc, dlogits, params.mat(lm_head));
    for (Eigen::Index i = 0; i < nce; ++i) dh_sorted.row(st.inv[static_cast<size_t>(b.ce_indexes[static_cast<size_t>(i)])]) += dhc.row(i);
  }
  const Eigen::Index nm = o.mse_preds.rows();
  if (nm) {
    std::vector<float> coef(static_cast<size_t>(nm), st.loss_cfg.mse_weight / static_cast<float>(nm));
    Mat dp(nm, o.mse_preds.cols());
    ops::mse_backward(dp, o.mse_preds, o.mse_target, coef);
    ops::linear_backward_weights(params.grad_mat(llm2vae_w), params.grad(llm2vae_b), dp, st.mse_hidden);
    Mat dhm = Mat::Zero(nm, H);
    ops::linear_backward_input(dhm, dp, params.mat(llm2vae_w));
    for (Eigen::Index j = 0; j < nm; ++j) dh_sorted.row(st.inv[static_cast<size_t>(b.mse_indexes[static_cast<size_t>(j)])]) += dhm.row(j);
  }
  const Mat dx = decoder.backward(params, dh_sorted, st.dec);
  if (trainable(embed_tokens)) {
    auto dE = params.grad_mat(embed_tokens);
    for (size_t i = 0; i < b.text_ids.size(); ++i) dE.row(b.text_ids[i]) += dx.row(st.inv[static_cast<size_t>(b.text_indexes[i])]);
  }
  if (!b.vit_token_indexes.empty()) {
    Mat dv(static_cast<Eigen::Index>(b.vit_token_indexes.size()), H);
    for (size_t i = 0; i < b.vit_token_indexes.size(); ++i)
      dv.row(static_cast<Eigen::Index>(i)) = dx.row(st.inv[static_cast<size_t>(b.vit_token_indexes[i])]);
    vit.backward(params, dv, st.vit);
  }
  if (!b.vae_token_indexes.empty()) {
    Mat dl(static_cast<Eigen::Index>(b.vae_token_indexes.size()), H);
    for (size_t i = 0; i < b.vae_token_indexes.size(); ++i)
      dl.row(static_cast<Eigen::Index>(i)) = dx.row(st.inv[static_cast<size_t>(b.vae_token_indexes[i])]);
    ops::linear_backward_weights(params.grad_mat(vae2llm_w), params.grad(vae2llm_b), dl, st.latent_xt);
    time_embedder.backward(params, dl, st.temb);
  }
}

}  // namespace insightmap::model
