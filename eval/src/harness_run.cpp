// run_harness: benchmark generation and every policy over it, scenes in parallel; the metrics.
#include "insightmap/eval/baselines.hpp"
#include "insightmap/eval/harness.hpp"
#include "insightmap/eval/score_io.hpp"

#include "harness_internal.hpp"

#include "insightmap/data/example.hpp"
#include "insightmap/foundation/parallel.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/tasks/grounding.hpp"
#include "insightmap/tasks/nav_agent.hpp"

#include <omp.h>

#include <atomic>
#include <chrono>
#include <exception>
#include <mutex>

namespace insightmap::eval {

namespace {

int share(int total, int parts, int i) { return total / parts + (i < total % parts ? 1 : 0); }

// Runs fn(i) for i in [0, n) on `threads` workers (foundation::parallel_for: the first exception
// reaches the caller). With several workers each runs its model single-threaded: the parallelism is
// across scenes.
void parallel_for(int n, int threads, const std::function<void(int)>& fn) {
  const bool across = std::min(threads, n) > 1;
  foundation::parallel_for(threads, static_cast<std::size_t>(std::max(0, n)), [&](std::size_t i, int) {
    if (across) omp_set_num_threads(1);
    fn(static_cast<int>(i));
  });
}

bool has(const std::vector<std::string>& v, const std::string& s) { return std::find(v.begin(), v.end(), s) != v.end(); }

// The episode of the same scene whose instruction the blind control gets: the next one (cyclic)
// with a different goal object, else simply the next one; -1 with a single episode.
int blind_source(const std::vector<data::NavEpisode>& eps, std::size_t i) {
  const std::size_t n = eps.size();
  if (n < 2) return -1;
  for (std::size_t k = 1; k < n; ++k) {
    const std::size_t j = (i + k) % n;
    if (eps[j].goal_object != eps[i].goal_object && eps[j].episode.instruction_text != eps[i].episode.instruction_text)
      return static_cast<int>(j);
  }
  return static_cast<int>((i + 1) % n);
}

struct SceneOutput {
  std::vector<EpisodeRecord> episodes;
  std::vector<QuestionRecord> questions;
  std::vector<GroundRecord> grounding;
};

// Model replies are byte strings (a byte-level BPE can stop inside a UTF-8 sequence or emit
// invalid bytes); the text metrics require UTF-8, so each invalid byte becomes '?'.
std::string valid_utf8(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  std::size_t i = 0;
  while (i < s.size()) {
    const auto c = static_cast<unsigned char>(s[i]);
    int n = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xE ? 3 : (c >> 3) == 0x1E ? 4 : 0;
    bool ok = n > 0 && i + static_cast<std::size_t>(n) <= s.size() && !(n == 2 && c < 0xC2) && !(n == 4 && c > 0xF4);
    for (int k = 1; ok && k < n; ++k) ok = (static_cast<unsigned char>(s[i + static_cast<std::size_t>(k)]) >> 6) == 0x2;
    if (ok) {
      out.append(s, i, static_cast<std::size_t>(n));
      i += static_cast<std::size_t>(n);
    } else {
      out += '?';
      ++i;
    }
  }
  return out;
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

HarnessResult run_harness(const HarnessConfig& config, const LoadedModel* model,
                          const std::function<void(const std::string&)>& progress) {
  config.validate();
  const auto t_start = std::chrono::steady_clock::now();
  HarnessResult res;
  res.config = config;
  res.checkpoint = model ? model->dir : "";
  res.scene_seeds = config.scene_seeds.empty()
                        ? spatial::scene_seeds_for_split(spatial::parse_split(config.split), config.scenes)
                        : config.scene_seeds;
  const auto& b = config.baselines;
  if (!model && has(b, "blind")) throw std::invalid_argument("baseline 'blind' runs the checkpoint; give --checkpoint");
  if (!model && has(b, "model")) throw std::invalid_argument("policy 'model' needs a checkpoint");
  if (model && (model->task.map_variant != config.nav.map_variant ||
                model->task.map_variant != config.statics.map_variant))
    throw std::invalid_argument(std::string("checkpoint map_variant '") + tasks::map_variant_name(model->task.map_variant) +
                                "' differs from the harness map variants (nav '" +
                                tasks::map_variant_name(config.nav.map_variant) + "', static '" +
                                tasks::map_variant_name(config.statics.map_variant) + "')");
  const bool nav = config.tasks.count(tasks::TaskKind::navigation) > 0;
  std::vector<std::string> nav_policies, qa_policies, ground_policies;
  if (model) nav_policies.push_back("model"), qa_policies.push_back("model"), ground_policies.push_back("model");
  for (const char* p : {"blind", "random", "forward", "expert"})
    if (has(b, p)) nav_policies.push_back(p);
  if (has(b, "mfa")) qa_policies.push_back("mfa");
  if (has(b, "random-box")) ground_policies.push_back("random-box");

  // Phase 1: the benchmark scenes.
  const int k = static_cast<int>(res.scene_seeds.size());
  std::vector<BenchScene> scenes(static_cast<std::size_t>(k));
  parallel_for(k, config.threads, [&](int i) {
    scenes[static_cast<std::size_t>(i)] = make_bench_scene(res.scene_seeds[static_cast<std::size_t>(i)],
                                                           nav ? share(config.episodes, k, i) : 0,
                                                           share(config.questions, k, i), config);
  });
  // MFA answers from train scenes (never the evaluated questions).
  std::string mfa_qa, mfa_sqa;
  if (has(qa_policies, "mfa")) {
    HarnessConfig tc = config;
    tc.scene_seeds.clear();
    tc.split = "train";
    tc.tasks.erase(tasks::TaskKind::grounding);
    tc.tasks.erase(tasks::TaskKind::navigation);
    const auto seeds = spatial::scene_seeds_for_split(spatial::Split::train, config.mfa_scenes);
    std::vector<BenchScene> train(seeds.size());
    parallel_for(static_cast<int>(seeds.size()), config.threads, [&](int i) {
      train[static_cast<std::size_t>(i)] = make_bench_scene(seeds[static_cast<std::size_t>(i)], 0, 24, tc);
    });
    std::vector<data::Example> qa, sqa;
    for (auto& s : train) {
      qa.insert(qa.end(), s.qa.begin(), s.qa.end());
      sqa.insert(sqa.end(), s.sqa.begin(), s.sqa.end());
    }
    mfa_qa = most_frequent_answer(qa);
    mfa_sqa = most_frequent_answer(sqa);
  }
  std::vector<const data::NavEpisode*> all_eps;
  for (const auto& s : scenes)
    for (const auto& e : s.episodes) all_eps.push_back(&e);
  const std::vector<double> freq = expert_macro_frequencies(all_eps, config.nav.macro);

  // Phase 2: every policy on every scene.
  std::vector<SceneOutput> outs(static_cast<std::size_t>(k));
  std::mutex log_mu;
  std::atomic<int> done{0};
  parallel_for(k, config.threads, [&](int si) {
    const BenchScene& bs = scenes[static_cast<std::size_t>(si)];
    SceneOutput& out = outs[static_cast<std::size_t>(si)];
    int first_global = 0;
    for (int j = 0; j < si; ++j) first_global += static_cast<int>(scenes[static_cast<std::size_t>(j)].episodes.size());
    for (const auto& pname : nav_policies) {
      std::unique_ptr<NavPolicy> pol;
      if (is_model_policy(pname)) pol = make_model_policy(*model, pname, config.decode_tokens);
      else if (pname == "random") pol = make_random_policy(freq, config.nav.macro);
      else if (pname == "forward") pol = make_forward_policy(config.nav.macro);
      else pol = make_expert_policy(config.nav);
      for (std::size_t i = 0; i < bs.episodes.size(); ++i) {
        const data::NavEpisode& ep = bs.episodes[i];
        std::string instr = ep.episode.instruction_text, from = ep.episode.episode_id;
        if (pname == "blind") {
          const int j = blind_source(bs.episodes, i);
          if (j < 0) continue;  // a scene with one episode has no other instruction to swap in
          instr = bs.episodes[static_cast<std::size_t>(j)].episode.instruction_text;
          from = bs.episodes[static_cast<std::size_t>(j)].episode.episode_id;
        }
        const bool frames = first_global + static_cast<int>(i) < config.figure_episodes;
        EpisodeRecord r = run_nav_episode(bs, ep, instr, *pol, config, frames,
                                          harness_mix(config.seed, harness_hash(pname + ep.episode.episode_id)));
        r.instruction_from = from;
        out.episodes.push_back(std::move(r));
      }
    }
    // Static tasks.
    auto static_task = [&](const std::vector<data::Example>& exs, const char* task, const std::string& mfa) {
      for (const auto& pname : qa_policies) {
        std::unique_ptr<tasks::ReplyDecoder> dec;
        if (pname == "model")
          dec = std::make_unique<tasks::ReplyDecoder>(
              model->bagel, tasks::ModelInputs{&model->bagel.cfg, &model->tokenizer, &model->vae},
              tasks::DecodeOptions{32, true});
        for (const auto& ex : exs) {
          QuestionRecord q;
          q.policy = pname;
          q.task = task;
          q.id = ex.id;
          q.scene_id = ex.scene_id;
          q.question = ex.situation.empty() ? ex.question : ex.situation + " " + ex.question;
          q.answers = ex.answers;
          q.type = ex.meta.value("type", std::string());
          const auto t0 = std::chrono::steady_clock::now();
          q.prediction = pname == "model" ? valid_utf8(dec->reply(data::to_context(ex, model->task, false)).text) : mfa;
          q.ms = ms_since(t0);
          out.questions.push_back(std::move(q));
        }
      }
    };
    static_task(bs.qa, "qa", mfa_qa);
    static_task(bs.sqa, "sqa", mfa_sqa);
    for (const auto& pname : ground_policies) {
      std::unique_ptr<tasks::ReplyDecoder> dec;
      if (pname == "model")
        dec = std::make_unique<tasks::ReplyDecoder>(
            model->bagel, tasks::ModelInputs{&model->bagel.cfg, &model->tokenizer, &model->vae},
            tasks::DecodeOptions{64, true});
      std::mt19937_64 rng(harness_mix(config.seed, harness_hash("random-box" + bs.scene->id)));
      for (const auto& ex : bs.ground) {
        GroundRecord g;
        g.policy = pname;
        g.id = ex.id;
        g.scene_id = ex.scene_id;
        g.description = ex.description;
        g.item = ground_truth_item(ex, *bs.scene);
        const auto t0 = std::chrono::steady_clock::now();
        if (pname == "model") {
          g.prediction = valid_utf8(dec->reply(data::to_context(ex, model->task, false)).text);
          tasks::GroundingParseOptions po;
          po.num_frames = static_cast<int>(ex.views.size());
          const tasks::GroundingParse p = tasks::parse_grounding(g.prediction, po);
          g.parse_ok = p.ok;
          g.parse_reason = p.reason;
          g.item.pred = p.ok ? box_in_target_frame(p.box, ex) : Box3{};  // unparseable: zero box, IoU 0
        } else {
          g.item.pred = random_category_box(ex, *bs.scene, rng);
          g.parse_ok = true;
          g.prediction = "random box of the category";
        }
        g.ms = ms_since(t0);
        g.result = evaluate_ground_item(g.item);
        out.grounding.push_back(std::move(g));
      }
    }
    if (progress) {
      std::lock_guard<std::mutex> lock(log_mu);
      progress("scene " + bs.scene->id + " done (" + std::to_string(++done) + "/" + std::to_string(k) + "): " +
               std::to_string(out.episodes.size()) + " episode runs, " + std::to_string(out.questions.size()) +
               " answers, " + std::to_string(out.grounding.size()) + " boxes");
    }
  });
  for (auto& o : outs) {
    for (auto& e : o.episodes) res.episodes.push_back(std::move(e));
    for (auto& q : o.questions) res.questions.push_back(std::move(q));
    for (auto& g : o.grounding) res.grounding.push_back(std::move(g));
  }
  res.seconds = ms_since(t_start) / 1000.0;
  res.metrics = compute_metrics(res);
  return res;
}

nlohmann::json compute_metrics(const HarnessResult& r, const MeteorScorer* shared_meteor) {
  using nlohmann::json;
  std::unique_ptr<MeteorScorer> own;  // METEOR loads WordNet: only when QA answers are scored
  auto meteor = [&]() -> const MeteorScorer& {
    if (shared_meteor) return *shared_meteor;
    if (!own) own = std::make_unique<MeteorScorer>();
    return *own;
  };
  const std::string split = r.config.split_label();
  json m;
  m["meta"] = {{"split", split},
               {"scene_seeds", r.scene_seeds},
               {"checkpoint", r.checkpoint},
               {"seed", r.config.seed},
               {"success_distance_m", r.config.nav.goal_radius},
               {"seconds", r.seconds}};
  // Navigation, per style and together.
  std::map<std::string, std::map<std::string, std::vector<const EpisodeRecord*>>> groups;  // key -> policy -> eps
  for (const auto& e : r.episodes) {
    groups["nav_" + e.style][e.policy].push_back(&e);
    groups["nav_all"][e.policy].push_back(&e);
  }
  for (const auto& [key, by_policy] : groups)
    for (const auto& [policy, eps] : by_policy) {
      std::vector<NavEpisode> tr;
      std::vector<NavMetrics> per;
      double coll = 0, pf = 0, ms = 0, steps = 0;
      for (const auto* e : eps) {
        tr.push_back(e->trace);
        per.push_back(e->metrics);
        coll += e->collisions;
        pf += e->parse_failures;
        ms += e->policy_ms;
        steps += e->macro_steps;
      }
      json mean = nav_report_json(tr, per)["mean"];
      const double n = static_cast<double>(eps.size());
      mean["collisions"] = coll / n;
      mean["parse_failures"] = pf / n;
      mean["macro_steps"] = steps / n;
      mean["policy_ms_per_step"] = steps > 0 ? ms / steps : 0.0;
      m[key][split][policy] = mean;
    }
  // QA / situated QA.
  std::map<std::string, std::map<std::string, std::pair<std::vector<QaReference>, std::vector<QaPrediction>>>> qa;
  for (const auto& q : r.questions) {
    auto& [refs, preds] = qa[q.task][q.policy];
    refs.push_back({q.id, q.answers});
    preds.push_back({q.id, q.prediction});
  }
  for (const auto& [task, by_policy] : qa)
    for (const auto& [policy, rp] : by_policy)
      for (QaPipeline p : {QaPipeline::kLeo, QaPipeline::kRaw}) {
        json o;
        if (task == "qa") {
          o = qa_report_json(evaluate_qa(rp.first, rp.second, p, meteor()), false);
          o.erase("per_item");
        } else {
          const ExactMatchSummary s = evaluate_exact_match(rp.first, rp.second, p);
          o = {{"EM", s.em}, {"EM-R", s.em_refined}, {"EM-first-match", s.em_first}, {"count", s.count}};
        }
        m[task][split][policy][pipeline_name(p)] = o;
      }
  // Grounding.
  std::map<std::string, std::vector<const GroundRecord*>> gr;
  for (const auto& g : r.grounding) gr[g.policy].push_back(&g);
  for (const auto& [policy, gs] : gr) {
    std::vector<GroundItem> items;
    int pf = 0;
    for (const auto* g : gs) {
      items.push_back(g->item);
      pf += g->parse_ok ? 0 : 1;
    }
    json o = ground_report_json(evaluate_grounding(items));
    o.erase("per_item");
    o["parse_failures"] = pf;
    m["ground"][split][policy] = o;
  }
  return m;
}

}  // namespace insightmap::eval
