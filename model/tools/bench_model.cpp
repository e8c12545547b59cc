// insightmap-bench-model: times the MoT decoder at a given size with random weights (ViT/VAE not
// involved): training forward (incl. losses), train step (forward + backward + AdamW), and decoding
// one token against a --tokens-long KV cache. Warm-up, --reps repetitions, median and spread.
// Prints a table, or one JSON line with --json.
#include "insightmap/model/adamw.hpp"
#include "insightmap/model/bagel.hpp"
#include "insightmap/model/inference.hpp"
#include "insightmap/model/ops.hpp"

#include <CLI/CLI.hpp>
#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <omp.h>
#include <malloc.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <random>

using namespace insightmap::model;

namespace {

struct Stats {
  double median = 0, min = 0, max = 0;
};
template <class F>
Stats time_ms(int warmup, int reps, F f) {
  for (int i = 0; i < warmup; ++i) f();
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    const auto a = std::chrono::steady_clock::now();
    f();
    t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - a).count());
  }
  std::sort(t.begin(), t.end());
  return {t[t.size() / 2], t.front(), t.back()};
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Benchmark the BAGEL MoT decoder (random weights)"};
  int hidden = 256, layers = 6, heads = 8, kv_heads = 2, inter = 1024, vocab = 2048, tokens = 320, gen = 64;
  int threads = 1, reps = 5, warmup = 1, decode_reps = 50;
  bool as_json = false, forward_only = false;
  app.add_option("--hidden", hidden)->check(CLI::PositiveNumber);
  app.add_option("--layers", layers)->check(CLI::PositiveNumber);
  app.add_option("--heads", heads)->check(CLI::PositiveNumber);
  app.add_option("--kv-heads", kv_heads)->check(CLI::PositiveNumber);
  app.add_option("--intermediate", inter)->check(CLI::PositiveNumber);
  app.add_option("--vocab", vocab)->check(CLI::Range(8, 1 << 22));
  app.add_option("--tokens", tokens, "packed sequence length (and decode cache length)")->check(CLI::Range(8, 1 << 16));
  app.add_option("--gen-tokens", gen, "latent tokens routed to the gen expert (a square number)")->check(CLI::NonNegativeNumber);
  app.add_option("--threads", threads)->check(CLI::Range(1, 256));
  app.add_option("--reps", reps, "timed repetitions (bounded)")->check(CLI::Range(1, 1000));
  app.add_option("--warmup", warmup)->check(CLI::Range(0, 100));
  app.add_option("--decode-reps", decode_reps)->check(CLI::Range(1, 100000));
  app.add_flag("--json", as_json, "print one JSON line");
  app.add_flag("--forward-only", forward_only, "time the training forward alone (for profiling it)");
  CLI11_PARSE(app, argc, argv);
  try {
    const int side = static_cast<int>(std::lround(std::sqrt(static_cast<double>(gen))));
    if (side * side != gen) throw std::invalid_argument("--gen-tokens " + std::to_string(gen) + " is not a square number");
    const int n_text = tokens - (gen ? gen + 2 : 0);
    if (n_text < 3) throw std::invalid_argument("--tokens too small for --gen-tokens");
    if (hidden % heads || heads % kv_heads || (hidden / heads) % 2)
      throw std::invalid_argument("--hidden/--heads/--kv-heads give no valid (even) head_dim and GQA grouping");
    if (vocab < 16) throw std::invalid_argument("--vocab must be >= 16");
    // Keep freed activation-sized blocks in the heap instead of returning them to the kernel after
    // every step (glibc would otherwise mmap/munmap them and re-fault zeroed pages each call).
    mallopt(M_MMAP_THRESHOLD, 64 << 20);
    mallopt(M_TRIM_THRESHOLD, 256 << 20);
    omp_set_num_threads(threads);
    Eigen::setNbThreads(threads);
    nlohmann::json j = {
        {"llm_config",
         {{"vocab_size", vocab}, {"hidden_size", hidden}, {"intermediate_size", inter}, {"num_hidden_layers", layers},
          {"num_attention_heads", heads}, {"num_key_value_heads", kv_heads}, {"rms_norm_eps", 1e-6},
          {"rope_theta", 1e6}, {"qk_norm", true}}},
        {"vit_config",
         {{"hidden_size", 8}, {"intermediate_size", 8}, {"num_hidden_layers", 1}, {"num_attention_heads", 1},
          {"image_size", 28}, {"patch_size", 14}}},
        {"vae_config", {{"ch", 32}, {"ch_mult", {1}}, {"num_res_blocks", 1}, {"z_channels", 16}}},
        {"latent_patch_size", 2},
        {"max_latent_size", std::max(side, 1)},
        {"vit_max_num_patch_per_side", 2},
        {"special_tokens",
         {{"bos_token_id", vocab - 4}, {"eos_token_id", vocab - 3}, {"start_of_image", vocab - 2}, {"end_of_image", vocab - 1}}}};
    const BagelConfig cfg = BagelConfig::from_json(j);
    Bagel m(cfg);
    m.init_random(1, 0.02f, 0.1f);
    std::mt19937_64 rng(2);
    std::uniform_int_distribution<int> tok(0, vocab - 5);
    std::vector<int> ids(static_cast<size_t>(n_text - 2));
    for (int& t : ids) t = tok(rng);
    std::vector<Sample> s(1);
    s[0].push_back(Split::text(ids, true));
    if (gen) {
      std::normal_distribution<float> nd(0.f, 1.f);
      Mat x0(gen, cfg.patch_latent_dim()), nz(gen, cfg.patch_latent_dim());
      for (Eigen::Index i = 0; i < x0.size(); ++i) {
        x0.data()[i] = nd(rng);
        nz.data()[i] = nd(rng);
      }
      s[0].push_back(Split::vae_noised(x0, nz, 0.5f, side, side));
    }
    const PackedBatch b = pack(s, cfg);
    TrainState st;
    m.decoder.plan_activations(st.dec, tokens);
    const Stats fwd = time_ms(warmup, reps, [&] { m.forward_train(b, st); });
    if (forward_only) {
      std::cout << nlohmann::json{{"forward_ms", fwd.median}, {"forward_ms_min", fwd.min}, {"forward_ms_max", fwd.max},
                                  {"gemm", ops::gemm_path()},
        {"weight_packs", m.decoder.weight_packs()}, {"weight_packs", m.decoder.weight_packs()},
                                  {"threads", threads}}
                       .dump()
                << std::endl;
      return 0;
    }
    AdamWConfig ac;
    ac.lr = 1e-5f;
    AdamW opt(m.params, ac);
    // The step's phases, timed inside every timed step (medians): where a train step goes.
    std::vector<double> t_zero, t_fwd, t_bwd, t_opt;
    const Stats step = time_ms(warmup, reps, [&] {
      using C = std::chrono::steady_clock;
      const auto t0 = C::now();
      m.params.zero_grad();
      const auto t1 = C::now();
      m.forward_train(b, st);
      const auto t2 = C::now();
      m.backward_train(st);
      const auto t3 = C::now();
      opt.step(m.params);
      const auto t4 = C::now();
      const auto ms = [](auto a, auto z) { return std::chrono::duration<double, std::milli>(z - a).count(); };
      t_zero.push_back(ms(t0, t1));
      t_fwd.push_back(ms(t1, t2));
      t_bwd.push_back(ms(t2, t3));
      t_opt.push_back(ms(t3, t4));
    });
    const auto median = [](std::vector<double> v) {
      std::sort(v.begin(), v.end());
      return v.empty() ? 0.0 : v[v.size() / 2];
    };
    // decode: one token against a `tokens`-long cache (rolled back after every step)
    KvCache cache = make_cache(m, tokens + 8);
    std::vector<int> ctx(static_cast<size_t>(tokens));
    for (int& t : ctx) t = tok(rng);
    prefill_text(m, cache, ctx);
    const int len = cache.len, rope = cache.rope;
    const auto decode_once = [&] {
      cache.truncate(len, rope);
      return decode_step(m, cache, 5);
    };
    const Stats dec = time_ms(std::max(warmup, 3), decode_reps, decode_once);
    const RowVec ref = decode_once();
    // the same with bfloat16 decode weights (DecodeWeights), and how far its logits are from f32's
    m.set_decode_weights(DecodeWeights::bf16);
    const RowVec low = decode_once();
    const Stats dec16 = time_ms(std::max(warmup, 3), decode_reps, decode_once);
    m.set_decode_weights(DecodeWeights::f32);
    Eigen::Index top_ref = 0, top_low = 0;
    ref.maxCoeff(&top_ref);
    low.maxCoeff(&top_low);
    const double bf16_err = (low - ref).cwiseAbs().maxCoeff() / std::max(1e-30f, ref.cwiseAbs().maxCoeff());
    // FLOPs of the training forward: 2 per multiply-add of every GEMM
    const double T = tokens, H = hidden, hd = hidden / heads, QD = heads * hd, KD = kv_heads * hd;
    const double per_layer = 2 * T * (H * QD + 2 * H * KD + QD * H + 3 * H * inter) + 2 * 2 * T * T * hd * heads;
    const double heads_flops = 2.0 * static_cast<double>(b.ce_indexes.size()) * H * vocab +
                               2.0 * static_cast<double>(b.mse_indexes.size()) * H * cfg.patch_latent_dim() +
                               2.0 * gen * cfg.patch_latent_dim() * H;
    const double fwd_flops = layers * per_layer + heads_flops;
    struct rusage ru {};
    getrusage(RUSAGE_SELF, &ru);
    nlohmann::json out = {
        {"forward_ms", fwd.median},
        {"forward_ms_min", fwd.min},
        {"forward_ms_max", fwd.max},
        {"train_step_ms", step.median},
        {"train_step_ms_min", step.min},
        {"train_step_ms_max", step.max},
        {"train_zero_grad_ms", median(t_zero)},
        {"train_forward_ms", median(t_fwd)},
        {"train_backward_ms", median(t_bwd)},
        {"train_optimizer_ms", median(t_opt)},
        {"decode_ms_per_token", dec.median},
        {"decode_ms_min", dec.min},
        {"decode_ms_max", dec.max},
        {"decode_bf16_ms_per_token", dec16.median},
        {"decode_bf16_ms_min", dec16.min},
        {"decode_bf16_logit_rel_err", bf16_err},
        {"decode_bf16_same_argmax", top_ref == top_low},
        {"gflops", fwd_flops / (fwd.median * 1e6)},
        {"train_gflops", 3 * fwd_flops / (step.median * 1e6)},
        {"peak_rss_mb", static_cast<double>(ru.ru_maxrss) / 1024.0},
        {"threads", threads},
        {"reps", reps},
        {"tokens", tokens},
        {"gen_tokens", gen},
        {"params", static_cast<double>(m.params.total_floats())},
        {"activation_arena_mb", static_cast<double>(st.dec.arena.total_floats()) * 4 / (1024.0 * 1024.0)},
        {"gemm", ops::gemm_path()},
        {"weight_packs", m.decoder.weight_packs()},
#ifdef __AVX2__
        {"simd", "avx2"},
#else
        {"simd", "sse2"},
#endif
    };
    if (as_json) {
      std::cout << out.dump() << std::endl;
    } else {
      std::printf("forward      %9.2f ms (min %.2f, max %.2f)  %.1f GFLOP/s\n", fwd.median, fwd.min, fwd.max,
                  out["gflops"].get<double>());
      std::printf("train step   %9.2f ms (min %.2f, max %.2f)  %.1f GFLOP/s\n", step.median, step.min, step.max,
                  out["train_gflops"].get<double>());
      std::printf("decode       %9.3f ms/token with a %d-token cache\n", dec.median, tokens);
      std::printf("decode bf16  %9.3f ms/token (bf16 weights; logits within %.1e of f32's, relative)\n", dec16.median,
                  bf16_err);
      std::printf("peak RSS     %9.1f MB\n", out["peak_rss_mb"].get<double>());
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "insightmap-bench-model: " << e.what() << "\n";
    return 2;
  }
}
