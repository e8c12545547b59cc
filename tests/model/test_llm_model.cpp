// The whole Bagel model on a tiny random config: finite differences of total_loss w.r.t. every
// trainable tensor, KV-cache inference agreeing with the training forward, batched decoding,
// sampling, CFG, checkpoints and the activation arena.
#include "insightmap/model/adamw.hpp"
#include "insightmap/model/bagel.hpp"
#include "insightmap/model/inference.hpp"
#include "test_llm_util.hpp"

#include <gtest/gtest.h>

#include <filesystem>

using namespace insightmap::model;
using namespace insightmap::model::testing;

namespace {

Bagel tiny_model(uint64_t seed = 3) {
  Bagel m(tiny_config());
  // std 0.2 (not BAGEL's 0.02) so every gradient is well above float32 rounding of the loss
  m.init_random(seed, 0.2f, 0.1f);
  return m;
}

float loss_of(Bagel& m, const PackedBatch& b) {
  TrainState st;
  return m.forward_train(b, st);
}

}  // namespace

// Central differences of the float32 total loss with h = 1e-2 per probed entry. Rounding of the
// loss (|L| ~ 5, eps_f32 ~ 6e-8) contributes ~3e-7 / 2h = 1.5e-5; the truncation error
// h^2/6 * d3L is ~1e-5 * |d3L| and dominates for entries feeding a softmax or a norm. So each
// probe must agree to 2e-4 absolute + 3e-2 relative. The largest-|g| entry of every tensor is
// probed (a wrong backward shows there first) plus two random entries.
TEST(LlmModel, FiniteDifferencesOfTheWholeModel) {
  Bagel m = tiny_model();
  const PackedBatch b = pack(tiny_samples(m.cfg), m.cfg);
  m.params.zero_grad();
  TrainState st;
  m.forward_train(b, st);
  m.backward_train(st);
  std::mt19937_64 rng(11);
  int tensors = 0;
  for (int id = 0; id < m.params.size(); ++id) {
    const auto& inf = m.params.info(id);
    if (!inf.trainable) continue;
    ++tensors;
    const float* g = m.params.grad(id);
    size_t best = 0;
    for (size_t i = 0; i < inf.size; ++i)
      if (std::abs(g[i]) > std::abs(g[best])) best = i;
    if (inf.name.rfind("vit_model.", 0) == 0 && inf.name.find("self_attn.k_proj.bias") != std::string::npos) {
      // analytically zero (README 6.1: a key bias shifts every score of a query equally)
      EXPECT_LT(std::abs(g[best]), 1e-6f) << inf.name;
      continue;
    }
    ASSERT_GT(std::abs(g[best]), 1e-6f) << inf.name << " gets no gradient";
    std::uniform_int_distribution<size_t> pick(0, inf.size - 1);
    for (size_t i : {best, pick(rng), pick(rng)}) {
      // every write goes through value(): a pointer kept across a forward is stale (ParamStore::version)
      const auto set = [&](float x) { m.params.value(id)[i] = x; };
      const float v0 = m.params.value(id)[i];
      set(v0 + 1e-2f);
      const double lp = loss_of(m, b);
      set(v0 - 1e-2f);
      const double lm = loss_of(m, b);
      set(v0);
      const double fd = (lp - lm) / 2e-2;
      EXPECT_NEAR(fd, g[i], 2e-4 + 3e-2 * std::abs(g[i])) << inf.name << "[" << i << "]";
    }
  }
  // every trainable tensor of the tiny model was probed: both branches, embeddings, heads,
  // vae2llm/llm2vae, the time embedder, ViT and connector
  EXPECT_EQ(tensors, m.params.size() - 2);
}

TEST(LlmModel, OneTrainStateReusedAcrossBatchesGivesTheGradientsOfAFreshOne) {
  // The trainer keeps one TrainState (its activation arena planned once) for every micro-step.
  Bagel m = tiny_model();
  const auto samples = tiny_samples(m.cfg, 5);
  const PackedBatch big = pack(samples, m.cfg), small = pack({samples[1]}, m.cfg);
  ASSERT_LT(small.seq_len, big.seq_len);
  TrainState fresh;
  m.params.zero_grad();
  m.forward_train(small, fresh);
  m.backward_train(fresh);
  const std::vector<float> want(m.params.grads().begin(), m.params.grads().end());
  TrainState reused;
  m.decoder.plan_activations(reused.dec, big.seq_len);
  m.forward_train(big, reused);
  m.backward_train(reused);
  m.params.zero_grad();
  m.forward_train(small, reused);  // shorter: the arena holds the longer batch's values
  m.backward_train(reused);
  EXPECT_EQ(reused.out.ce_loss, fresh.out.ce_loss);
  EXPECT_EQ(reused.out.mse_loss, fresh.out.mse_loss);
  float worst = 0.f;
  for (size_t i = 0; i < want.size(); ++i) worst = std::max(worst, std::abs(m.params.grads()[i] - want[i]));
  EXPECT_EQ(worst, 0.f);
}

TEST(LlmModel, AdamWLossFallsMonotonicallyOverTwentySteps) {
  Bagel m = tiny_model(5);
  const PackedBatch b = pack(tiny_samples(m.cfg, 21), m.cfg, CeWeighting::LengthReweight);
  AdamWConfig ac;
  ac.lr = 3e-3f;
  ac.weight_decay = 0.01f;
  AdamW opt(m.params, ac);
  const std::vector<float> pos_before(m.params.value(m.latent_pos), m.params.value(m.latent_pos) + 16);
  float prev = 0, first = 0;
  for (int step = 0; step < 20; ++step) {
    m.params.zero_grad();
    TrainState st;
    const float l = m.forward_train(b, st);
    m.backward_train(st);
    clip_grad_norm(m.params, 1.0);
    opt.step(m.params);
    if (step == 0) first = l;
    else EXPECT_LT(l, prev) << "step " << step;
    prev = l;
  }
  EXPECT_LT(prev, 0.8f * first);
  // frozen sin-cos table untouched
  EXPECT_EQ(std::vector<float>(m.params.value(m.latent_pos), m.params.value(m.latent_pos) + 16), pos_before);
}

TEST(LlmModel, ClipGradNormScalesToTheLimit) {
  Bagel m = tiny_model();
  const PackedBatch b = pack(tiny_samples(m.cfg), m.cfg);
  m.params.zero_grad();
  TrainState st;
  m.forward_train(b, st);
  m.backward_train(st);
  const double n0 = clip_grad_norm(m.params, 0.0);  // 0: measure only
  ASSERT_GT(n0, 0.1);
  EXPECT_NEAR(clip_grad_norm(m.params, n0 / 4), n0, 1e-6 * n0);
  EXPECT_NEAR(clip_grad_norm(m.params, 0.0), n0 / 4, 1e-4 * n0);
}

// Chunk-by-chunk prefill must equal the training forward over the same sequence (text causal,
// images full, positions as in 5.9), and the flow query must equal the noised split's MSE head.
TEST(LlmModel, KvCachePrefillAndFlowQueryAgreeWithTheTrainingForward) {
  Bagel m = tiny_model();
  std::mt19937_64 rng(9);
  const int pd = 3 * 2 * 2, D = m.cfg.patch_latent_dim();
  const Mat patches = randn(6, pd, rng, 0.5f), x0 = randn(2, D, rng), xt = randn(4, D, rng);
  std::vector<Sample> s(1);
  s[0].push_back(Split::text({1, 2, 3}, false));
  s[0].push_back(Split::vit(patches, 2, 3));
  s[0].push_back(Split::vae_clean(x0, 1, 2));
  s[0].push_back(Split::text({4, 5}, true));
  // a noised split with x0 = 0 and noise = x_t at t = 1 gives exactly x_t as its input at t = 1
  s[0].push_back(Split::vae_noised(Mat::Zero(4, D), xt, 1.f, 2, 2));
  const PackedBatch b = pack(s, m.cfg);
  TrainState st;
  m.forward_train(b, st);
  Mat full_logits(b.seq_len, m.cfg.llm.vocab_size);
  ops::linear_forward(full_logits, st.out.last_hidden, m.params.mat(m.lm_head), nullptr);

  KvCache c = make_cache(m, 4);  // small capacity: growth is exercised
  const Mat l0 = prefill_text(m, c, wrap_text(m, {1, 2, 3}));
  prefill_vit(m, c, patches, {0, 1, 2, 4, 5, 6});
  prefill_vae(m, c, x0, 1, 2);
  const Mat l3 = prefill_text(m, c, wrap_text(m, {4, 5}));
  EXPECT_EQ(c.len, 5 + 8 + 4 + 4);
  EXPECT_EQ(c.rope, 5 + 1 + 1 + 4);
  EXPECT_LE((l0 - full_logits.topRows(5)).cwiseAbs().maxCoeff(), 1e-5f);
  EXPECT_LE((l3 - full_logits.middleRows(17, 4)).cwiseAbs().maxCoeff(), 1e-5f);
  const int len = c.len;
  const Mat v = flow_velocity(m, c, xt, 1.f, 2, 2);
  EXPECT_EQ(c.len, len) << "the flow query must not be cached";
  EXPECT_LE((v - st.out.mse_preds).cwiseAbs().maxCoeff(), 1e-5f);
}

TEST(LlmModel, PackedPrefillOfSeveralPiecesEqualsPrefillingPieceByPiece) {
  // What the server and the evaluator do with a navigation context: text, two ViT images of
  // different sizes (one ViT pass for both), two clean VAE images, text, all in one forward.
  Bagel m = tiny_model();
  std::mt19937_64 rng(11);
  const int pd = 3 * 2 * 2, D = m.cfg.patch_latent_dim();
  const Mat p1 = randn(6, pd, rng, 0.5f), p2 = randn(4, pd, rng, 0.5f), x1 = randn(2, D, rng), x2 = randn(4, D, rng);
  const std::vector<int> id1{0, 1, 2, 4, 5, 6}, id2{0, 1, 4, 5};
  KvCache one = make_cache(m, 4);
  prefill_text(m, one, wrap_text(m, {1, 2}));  // a committed prefix the packed pieces attend to
  KvCache packed = one;
  prefill_vit(m, one, p1, id1);
  prefill_text(m, one, wrap_text(m, {3}));
  prefill_vae(m, one, x1, 1, 2);
  prefill_vit(m, one, p2, id2);
  prefill_vae(m, one, x2, 2, 2);
  const Mat h = prefill_packed(m, packed,
                               {PrefillPiece::vit(p1, id1), PrefillPiece::text(wrap_text(m, {3})), PrefillPiece::vae(x1, 1, 2),
                                PrefillPiece::vit(p2, id2), PrefillPiece::vae(x2, 2, 2)});
  EXPECT_EQ(h.rows(), 8 + 3 + 4 + 6 + 6);
  EXPECT_EQ(packed.len, one.len);
  EXPECT_EQ(packed.rope, one.rope);
  for (int l = 0; l < m.cfg.llm.num_hidden_layers; ++l) {
    EXPECT_LE((packed.k[l].topRows(one.len) - one.k[l].topRows(one.len)).cwiseAbs().maxCoeff(), 1e-5f) << "layer " << l;
    EXPECT_LE((packed.v[l].topRows(one.len) - one.v[l].topRows(one.len)).cwiseAbs().maxCoeff(), 1e-5f) << "layer " << l;
  }
  // and the text after it reads the same context
  EXPECT_LE((prefill_text(m, packed, wrap_text(m, {4, 5})) - prefill_text(m, one, wrap_text(m, {4, 5}))).cwiseAbs().maxCoeff(),
            1e-5f);
  EXPECT_THROW(prefill_packed(m, packed, {PrefillPiece::vae(x1, 2, 2)}), std::invalid_argument);
}

TEST(LlmModel, IncrementalDecodingEqualsOneTextChunkAndBatchesAgree) {
  Bagel m = tiny_model();
  KvCache scene = make_cache(m);
  prefill_text(m, scene, wrap_text(m, {1, 2, 3, 4}));
  // greedy generation, then the same tokens as one causal chunk give the same logits
  KvCache a = scene;  // copy-on-extend: the scene prefix is shared
  SamplingOptions so;
  so.max_new_tokens = 5;
  so.stop_at_eos = false;
  const GenerateResult r = generate_text(m, a, so);
  ASSERT_EQ(r.ids.size(), 5u);
  EXPECT_EQ(r.fed[0], m.cfg.tokens.bos);
  EXPECT_EQ(r.positions, (std::vector<int>{6, 7, 8, 9, 10}));
  KvCache b = scene;
  const Mat chunk = prefill_text(m, b, r.fed);
  EXPECT_LE((chunk - r.logits).cwiseAbs().maxCoeff(), 1e-5f);
  for (int i = 0; i < 5; ++i) {
    Eigen::Index best;
    r.logits.row(i).maxCoeff(&best);
    EXPECT_EQ(r.ids[static_cast<size_t>(i)], best);
  }
  EXPECT_EQ(scene.len, 6) << "copies must not alias the prefix";
  // batched decode of three different caches equals one-by-one decoding
  KvCache c1 = scene, c2 = scene, c3 = make_cache(m);
  prefill_text(m, c2, {7, 8});
  prefill_text(m, c3, {9});
  KvCache d1 = c1, d2 = c2, d3 = c3;
  const Mat lb = decode_step_batch(m, {&c1, &c2, &c3}, {5, 6, 7});
  EXPECT_LE((lb.row(0) - decode_step(m, d1, 5)).cwiseAbs().maxCoeff(), 1e-5f);
  EXPECT_LE((lb.row(1) - decode_step(m, d2, 6)).cwiseAbs().maxCoeff(), 1e-5f);
  EXPECT_LE((lb.row(2) - decode_step(m, d3, 7)).cwiseAbs().maxCoeff(), 1e-5f);
  EXPECT_EQ(c2.len, d2.len);
  EXPECT_EQ(c2.rope, d2.rope);
  // truncate rolls a cache back to the shared prefix
  a.truncate(scene.len, scene.rope);
  EXPECT_LE((decode_step(m, a, 5) - decode_step(m, d1 = scene, 5)).cwiseAbs().maxCoeff(), 0.f);
}

TEST(LlmModel, SamplingIsSeededAndTopOneIsGreedy) {
  RowVec lg(6);
  lg << 0.1f, 2.f, -1.f, 1.9f, 0.f, 0.5f;
  std::mt19937_64 r1(5);
  SamplingOptions g;
  EXPECT_EQ(sample_token(lg, g, r1), 1);
  SamplingOptions t;
  t.temperature = 1.f;
  t.top_k = 1;
  EXPECT_EQ(sample_token(lg, t, r1), 1);
  t.top_k = 2;
  std::vector<int> a, b;
  std::mt19937_64 s1(42), s2(42);
  for (int i = 0; i < 50; ++i) {
    a.push_back(sample_token(lg, t, s1));
    b.push_back(sample_token(lg, t, s2));
  }
  EXPECT_EQ(a, b);
  for (int x : a) EXPECT_TRUE(x == 1 || x == 3);
  EXPECT_NE(std::count(a.begin(), a.end(), 3), 0);
}

TEST(LlmModel, EulerScheduleAndCfgRenorm) {
  const auto ts = euler_schedule(5, 3.f);
  const std::vector<float> want = {1.f, 0.9f, 0.75f, 0.5f, 0.f};  // README 6.3
  for (size_t i = 0; i < 5; ++i) EXPECT_NEAR(ts[i], want[i], 1e-7);
  Mat v(2, 2), vu(2, 2);
  v << 1, 0, 0, 1;
  vu << 0, 0, 0, 0;
  CfgOptions o;
  o.text_scale = 4.f;
  o.renorm_type = "global";
  // v_text = 4 v, global renorm scales back to |v|
  Mat r = apply_cfg(v, &vu, nullptr, o);
  EXPECT_NEAR(r.norm(), v.norm(), 1e-5);
  EXPECT_NEAR(r(0, 0), 1.f, 1e-5);
  o.renorm_min = 0.5f;
  r = apply_cfg(v, &vu, nullptr, o);
  EXPECT_NEAR(r(0, 0), 2.f, 1e-5);  // scale clamped at 0.5: 4 * 0.5
  o.renorm_min = 0.f;
  o.renorm_type = "channel";
  Mat v2(2, 2);
  v2 << 3, 4, 0, 1;
  r = apply_cfg(v2, &vu, nullptr, o);
  EXPECT_NEAR(r.row(0).norm(), 5.f, 1e-4);
  EXPECT_NEAR(r.row(1).norm(), 1.f, 1e-4);
  o.text_scale = 1.f;
  EXPECT_EQ(apply_cfg(v2, &vu, nullptr, o), v2);
  o.text_scale = 2.f;
  o.renorm_type = "per_pixel";
  EXPECT_THROW(apply_cfg(v2, &vu, nullptr, o), std::invalid_argument);
}

TEST(LlmModel, CheckpointRoundTrip) {
  Bagel m = tiny_model(8);
  const auto dir = std::filesystem::temp_directory_path() / ("insightmap_llm_ckpt_" + std::to_string(::getpid()));
  m.save(dir.string());
  Bagel n = Bagel::load(dir.string());
  EXPECT_EQ(n.params.values(), m.params.values());
  const PackedBatch b = pack(tiny_samples(m.cfg), m.cfg);
  EXPECT_EQ(loss_of(n, b), loss_of(m, b));
  std::filesystem::remove_all(dir);
  EXPECT_THROW(Bagel::load(dir.string()), std::exception);
}

TEST(LlmModel, ArenaRejectsAnUnplannedLength) {
  Bagel m = tiny_model();
  const PackedBatch b = pack(tiny_samples(m.cfg), m.cfg);
  TrainState st;
  m.decoder.plan_activations(st.dec, 16);
  // forward_train re-plans a too-small arena itself; the decoder alone must refuse
  Mat x = Mat::Zero(b.seq_len, m.cfg.llm.hidden_size);
  std::vector<int> pos(static_cast<size_t>(b.seq_len), 0);
  try {
    m.decoder.forward(m.params, x, b.seq_len, pos, BoolMat::Ones(b.seq_len, b.seq_len), st.dec);
    FAIL() << "an unplanned length was accepted";
  } catch (const std::length_error& e) {
    EXPECT_NE(std::string(e.what()).find("planned for at most 16 tokens"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("probs (NH*T,T)"), std::string::npos) << e.what();
  }
}

TEST(LlmModel, FreezeUndTrainsOnlyTheGenBranch) {
  BagelConfig cfg = tiny_config();
  cfg.llm.freeze_und = true;
  Bagel m(cfg);
  m.init_random(4, 0.2f, 0.1f);
  const PackedBatch b = pack(tiny_samples(cfg), cfg);
  m.params.zero_grad();
  TrainState st;
  m.forward_train(b, st);
  m.backward_train(st);
  const ParamId und = m.params.at("language_model.model.layers.0.mlp.up_proj.weight");
  const ParamId gen = m.params.at("language_model.model.layers.0.mlp_moe_gen.up_proj.weight");
  EXPECT_FALSE(m.params.info(und).trainable);
  EXPECT_FALSE(m.params.info(m.lm_head).trainable);
  EXPECT_EQ(m.params.grad_mat(und).cwiseAbs().maxCoeff(), 0.f);
  EXPECT_GT(m.params.grad_mat(gen).cwiseAbs().maxCoeff(), 0.f);
  const Mat before = m.params.mat(und);
  AdamW opt(m.params, AdamWConfig{});
  opt.step(m.params);
  EXPECT_EQ(Mat(m.params.mat(und)), before);
}

TEST(LlmModel, EulerGenerationWithTextCfg) {
  Bagel m = tiny_model();
  std::mt19937_64 rng(12);
  const int D = m.cfg.patch_latent_dim();
  KvCache cond = make_cache(m), uncond = make_cache(m);
  prefill_text(m, cond, wrap_text(m, {1, 2, 3, 4, 5}));
  prefill_text(m, uncond, wrap_text(m, {}));
  const Mat noise = randn(4, D, rng);
  ImageTrace plain, guided;
  const Mat a = generate_image(m, cond, &uncond, nullptr, noise, 2, 2, 4, 3.f, {}, &plain);
  CfgOptions cfg;
  cfg.text_scale = 4.f;
  cfg.renorm_type = "global";
  const Mat b = generate_image(m, cond, &uncond, nullptr, noise, 2, 2, 4, 3.f, cfg, &guided);
  ASSERT_EQ(plain.x.size(), 4u);  // 3 steps: x_0..x_3
  ASSERT_EQ(plain.v.size(), 3u);
  EXPECT_EQ(plain.x[0], noise);
  // x_{i+1} = x_i - v_i (t_i - t_{i+1})
  EXPECT_LE((plain.x[1] - (plain.x[0] - plain.v[0] * (plain.schedule[0] - plain.schedule[1]))).cwiseAbs().maxCoeff(), 1e-6f);
  EXPECT_GT((a - b).cwiseAbs().maxCoeff(), 1e-4f) << "guidance changed nothing";
  // global renorm: the guided velocity is never longer than the conditional one
  for (size_t i = 0; i < guided.v.size(); ++i) {
    const Mat vc = flow_velocity(m, cond, guided.x[i], guided.schedule[i], 2, 2);
    EXPECT_LE(guided.v[i].norm(), vc.norm() * (1 + 1e-5f));
  }
  EXPECT_EQ(cond.len, 7) << "generation must not extend the context";
}

// Decoding through bfloat16 weight copies (DecodeWeights::bf16): logits within the precision of
// bfloat16 of the float32 ones (each weight within 2^-8 relative; the logit error stays within 1 %
// of the largest logit here), the same greedy tokens where the float32 winner leads clearly, the
// prefill untouched (it reads float32), and switching back restores the float32 logits exactly.
TEST(LlmModel, Bf16DecodeWeightsStayWithinTheirPrecisionAndSwitchBackExactly) {
  Bagel m = tiny_model();
  KvCache scene = make_cache(m);
  const Mat pre32 = prefill_text(m, scene, wrap_text(m, {1, 2, 3, 4}));
  KvCache a = scene;
  const RowVec f32 = decode_step(m, a, 5);
  m.set_decode_weights(DecodeWeights::bf16);
  EXPECT_EQ(m.decoder.decode_weights(), DecodeWeights::bf16);
  KvCache pre16_cache = make_cache(m);
  const Mat pre16 = prefill_text(m, pre16_cache, wrap_text(m, {1, 2, 3, 4}));
  EXPECT_LE((pre16 - pre32).cwiseAbs().maxCoeff(), 1e-5f) << "a 6-token prefill reads the float32 weights";
  KvCache b = scene;
  const RowVec bf16 = decode_step(m, b, 5);
  const float err = (bf16 - f32).cwiseAbs().maxCoeff(), top = f32.cwiseAbs().maxCoeff();
  EXPECT_GT(err, 0.f) << "the bf16 copies were not used";
  EXPECT_LE(err, 1e-2f * top);
  RowVec sorted = f32;
  std::sort(sorted.data(), sorted.data() + sorted.size(), std::greater<float>());
  Eigen::Index i32, i16;
  f32.maxCoeff(&i32);
  bf16.maxCoeff(&i16);
  if (sorted[0] - sorted[1] > 2 * err) {
    EXPECT_EQ(i16, i32);
  }
  m.set_decode_weights(DecodeWeights::f32);
  KvCache c = scene;
  EXPECT_LE((decode_step(m, c, 5) - f32).cwiseAbs().maxCoeff(), 0.f);
  EXPECT_EQ(parse_decode_weights("bf16"), DecodeWeights::bf16);
  EXPECT_STREQ(decode_weights_name(DecodeWeights::f32), "f32");
  try {
    parse_decode_weights("fp8");
    FAIL() << "fp8 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'fp8'"), std::string::npos) << e.what();
  }
}
