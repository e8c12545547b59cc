// insightmap-data: build a corpus, print its statistics, draw a contact sheet (docs/data.md).
#include "insightmap/data/audit.hpp"
#include "insightmap/data/corpus.hpp"
#include "insightmap/data/sheet.hpp"
#include "insightmap/data/shard.hpp"

#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <algorithm>
#include <map>
#include <set>
#include <sstream>

using namespace insightmap;

namespace {

std::pair<std::uint64_t, std::uint64_t> parse_range(const std::string& s) {
  const auto dash = s.find('-');
  auto num = [&](const std::string& t) {
    if (t.empty() || t.find_first_not_of("0123456789") != std::string::npos)
      throw std::invalid_argument("--scenes '" + s + "': expected A-B or A with non-negative integers");
    return static_cast<std::uint64_t>(std::stoull(t));
  };
  if (dash == std::string::npos) return {num(s), num(s)};
  return {num(s.substr(0, dash)), num(s.substr(dash + 1))};
}

void parse_weights(const std::string& s, data::CorpusConfig& c) {
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto eq = item.find('=');
    if (eq == std::string::npos) throw std::invalid_argument("--static-weights item '" + item + "': expected task=weight");
    const std::string k = item.substr(0, eq);
    double v = 0;
    try {
      v = std::stod(item.substr(eq + 1));
    } catch (...) {
      throw std::invalid_argument("--static-weights '" + item + "': weight is not a number");
    }
    if (k == "qa") c.qa_weight = v;
    else if (k == "sqa") c.sqa_weight = v;
    else if (k == "ground") c.ground_weight = v;
    else throw std::invalid_argument("--static-weights: unknown task '" + k + "'; known: qa, sqa, ground");
  }
}

int cmd_stats(const std::string& dir) {
  const data::Dataset ds(dir);
  std::uint64_t bytes = 0;
  for (std::size_t s = 0; s < ds.num_shards(); ++s) bytes += std::filesystem::file_size(ds.shard(s).path());
  std::cout << "corpus " << dir << ": " << ds.size() << " examples in " << ds.num_shards() << " shards, " << bytes
            << " bytes (" << (ds.size() ? bytes / ds.size() : 0) << " bytes/example)\n";
  for (const auto& [t, n] : ds.task_counts())
    std::printf("  %-7s %8zu  %5.1f %%\n", t.c_str(), n, ds.size() ? 100.0 * n / ds.size() : 0.0);
  std::map<std::string, std::size_t> types, styles, actions;
  std::size_t views = 0, words = 0, nav = 0, nearer = 0;
  std::set<std::string> episodes;
  std::set<std::string> scenes;
  for (std::size_t i = 0; i < ds.size(); ++i) {
    const auto m = ds.get_meta(i);
    scenes.insert(m.value("scene_id", std::string()));
    views += m["views"].size();
    const auto& meta = m["meta"];
    const std::string task = m["task"];
    if (task == "nav") {
      ++nav;
      const std::string eid = meta.value("episode_id", std::string());
      if (episodes.insert(eid).second && meta.value("nearer_distractor", false)) ++nearer;
      styles[meta.value("style", std::string("?"))]++;
      const std::string ins = m["instruction"];
      words += static_cast<std::size_t>(std::count(ins.begin(), ins.end(), ' ') + 1);
      const int type = m["action"]["type"];
      actions[std::to_string(type) + "x" + std::to_string(m["action"]["steps"].get<int>())]++;
    } else {
      types[task + ":" + meta.value("type", std::string("box"))]++;
    }
  }
  std::cout << "scenes " << scenes.size() << ", mean views/example "
            << (ds.size() ? static_cast<double>(views) / ds.size() : 0.0) << "\n";
  if (nav) {
    std::cout << "navigation: " << episodes.size() << " episodes, " << nearer
              << " with a same-category distractor nearer the start than the goal\n";
    std::cout << "navigation: mean instruction words " << static_cast<double>(words) / nav << "; styles";
    for (const auto& [k, v] : styles) std::cout << " " << k << "=" << v;
    std::cout << "; macro actions (type x steps; 0 stop, 1 forward, 2 left, 3 right)";
    for (const auto& [k, v] : actions) std::cout << " " << k << "=" << v;
    std::cout << "\n";
  }
  std::cout << "static question types:";
  for (const auto& [k, v] : types) std::cout << " " << k << "=" << v;
  std::cout << "\n";
  return 0;
}

// The label audit (data/audit.hpp): printed as a table, optionally as JSON; with --gates the exit
// status says whether the labels pass issue 17's learnability gates.
int cmd_audit(const std::string& dir, const std::string& json_out, bool gates) {
  const data::Dataset ds(dir);
  const data::LabelAudit a = data::audit_labels(ds);
  std::printf("label audit of %s: %zu navigation episodes, %zu macro-actions\n", dir.c_str(), a.episodes, a.macros);
  std::printf("  mix (type x steps; 0 stop, 1 forward, 2 left, 3 right):");
  for (const auto& [k, v] : a.mix) std::printf(" %s=%.1f%%", k.c_str(), 100.0 * static_cast<double>(v) / static_cast<double>(a.macros));
  std::printf("\n");
  std::printf("  STOP share                     %6.1f %%\n", 100.0 * a.stop_share);
  std::printf("  single-step macros (non-STOP)  %6.1f %%   gate < 25 %%\n", 100.0 * a.single_step_share);
  std::printf("  turns reversing the last turn  %6.1f %%   gate < 10 %%  (immediately after: %.1f %%)\n",
              100.0 * a.turn_reversal_share, 100.0 * a.immediate_reversal_share);
  if (a.goal_visible_at_stop >= 0.0)
    std::printf("  goal in view at STOP           %6.1f %%   gate > 90 %% (of episodes)\n", 100.0 * a.goal_visible_at_stop);
  else
    std::printf("  goal in view at STOP           not recorded (corpus built before goal_pixel_share)\n");
  std::printf("  entropy H(a) %.3f, H(a|prev) %.3f, H(a|prev 2) %.3f nats\n", a.entropy, a.entropy_given_prev,
              a.entropy_given_prev2);
  std::printf("  accuracy caps: majority %.1f %%, knowing prev %.1f %%, knowing prev 2 %.1f %%\n",
              100.0 * a.majority_acc, 100.0 * a.prev_acc_cap, 100.0 * a.prev2_acc_cap);
  std::printf("  per episode: %.0f deg of turns, %.2f m forward\n", a.turn_deg_per_episode, a.forward_m_per_episode);
  if (!json_out.empty()) {
    std::ofstream f(json_out + ".tmp");
    f << a.to_json().dump(1) << "\n";
    f.close();
    if (!f) throw std::runtime_error("cannot write " + json_out + ".tmp");
    std::filesystem::rename(json_out + ".tmp", json_out);
  }
  const auto failed = a.failed_gates();
  for (const auto& g : failed) std::printf("  GATE FAILED: %s\n", g.c_str());
  if (failed.empty()) std::printf("  all learnability gates pass\n");
  return gates && !failed.empty() ? 3 : 0;
}

int cmd_sheet(const std::string& dir, const std::string& out, int per_task, int tile_px, std::uint64_t seed) {
  const data::Dataset ds(dir);
  std::vector<data::Example> picked;
  for (auto t : {tasks::TaskKind::navigation, tasks::TaskKind::qa, tasks::TaskKind::situated_qa,
                 tasks::TaskKind::grounding}) {
    const auto idx = ds.indices_of(t);
    const auto order = data::shuffled_indices(idx.size(), seed);
    for (std::size_t k = 0; k < order.size() && k < static_cast<std::size_t>(per_task); ++k)
      picked.push_back(ds.get(idx[order[k]]));
  }
  if (picked.empty()) throw std::runtime_error("corpus " + dir + " has no examples");
  data::SheetConfig sc;
  sc.per_task = per_task;
  sc.tile_px = tile_px;
  data::write_png_rgb(out, data::contact_sheet(picked, sc));
  std::cout << "wrote " << out << " (" << picked.size() << " examples)\n";
  return 0;
}

// Every text segment the model reads or writes, one per line, as the task layouts produce them:
// the corpus the shipped BPE tokenizer is trained on (model/tokenizer.hpp train_bpe).
int cmd_text(const std::string& dir, const std::string& out, std::size_t max_examples) {
  const data::Dataset ds(dir);
  const std::string tmp = out + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw std::runtime_error("cannot write " + tmp);
  const tasks::TaskConfig tc;
  std::size_t lines = 0, n = std::min(ds.size(), max_examples);
  for (std::size_t i = 0; i < n; ++i) {
    const tasks::Context c = data::to_context(ds.get(i), tc);
    for (const auto& seg : c.segments) {
      if (seg.kind != tasks::SegmentKind::text) continue;
      std::string t = seg.text;
      for (char& ch : t)
        if (ch == '\n' || ch == '\r') ch = ' ';
      std::fputs(t.c_str(), f);
      std::fputc('\n', f);
      ++lines;
    }
  }
  if (std::fclose(f) != 0) throw std::runtime_error("cannot write " + tmp);
  std::filesystem::rename(tmp, out);
  std::cout << "wrote " << lines << " text lines from " << n << " examples to " << out << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"insightmap-data: build the aligned training corpus (navigation transitions, QA, situated QA, "
               "grounding) as shards, print statistics, draw a contact sheet"};
  app.require_subcommand(1);
  data::CorpusConfig cfg;
  std::string out, scenes = "0-9", weights, map_variant = "full";
  int view_px = cfg.nav.view_px, current_px = cfg.nav.current_px, map_px = cfg.nav.map_px;
  bool quiet = false;
  auto* build = app.add_subcommand("build", "generate a corpus into --out DIR");
  build->add_option("--out", out, "output directory (created)")->required();
  build->add_option("--scenes", scenes, "procedural scene seeds A-B (inclusive); seed % 10 == 9 is val_unseen")
      ->capture_default_str();
  build->add_option("--examples", cfg.examples, "total examples (bounded mode: small N)")->capture_default_str();
  build->add_option("--workers", cfg.workers, "parallel scene workers")->capture_default_str();
  build->add_option("--seed", cfg.seed, "corpus seed")->capture_default_str();
  build->add_option("--nav-fraction", cfg.nav_fraction, "navigation share of the examples")->capture_default_str();
  build->add_option("--static-weights", weights, "static split, e.g. qa=0.45,sqa=0.25,ground=0.30");
  build->add_option("--view-px", view_px, "history / scene view side in pixels")->capture_default_str();
  build->add_option("--current-px", current_px, "navigation current view side")->capture_default_str();
  build->add_option("--map-px", map_px, "map side in pixels")->capture_default_str();
  build->add_option("--history-views", cfg.nav.max_history_views, "max navigation history views")->capture_default_str();
  build->add_option("--qa-views", cfg.statics.qa_views, "views per QA / situated QA context")->capture_default_str();
  build->add_option("--grounding-views", cfg.statics.grounding_views, "views per grounding context")->capture_default_str();
  build->add_option("--long-fraction", cfg.nav.long_fraction, "share of RxR-like long instructions")->capture_default_str();
  build->add_option("--map-variant", map_variant, "full | unnumbered | blank")->capture_default_str();
  std::string expert_kind = spatial::expert_kind_name(cfg.nav.expert.kind);
  build->add_option("--expert", expert_kind, "sight (learnable) | legacy (the first corpora's)")->capture_default_str();
  std::string expert_json;
  build->add_option("--expert-config", expert_json,
                    "expert settings as corpus.json's nav.expert, e.g. '{\"kind\":\"sight\",\"dead_band_deg\":20}' "
                    "(overrides --expert)");
  build->add_option("--png-compression", cfg.png_compression, "zlib level 0..9")->capture_default_str();
  build->add_flag("--quiet", quiet, "no progress bar");
  std::string dir;
  auto* stats = app.add_subcommand("stats", "per-task counts, bytes/example, question types of a corpus");
  stats->add_option("dir", dir, "corpus directory")->required();
  std::string audit_json;
  bool audit_gates = false;
  auto* audit = app.add_subcommand("audit", "label audit of the navigation examples: macro mix, single steps, turn "
                                             "reversals, goal in view at STOP, label entropy");
  audit->add_option("dir", dir, "corpus directory")->required();
  audit->add_option("--json", audit_json, "also write the figures as JSON to this file");
  audit->add_flag("--gates", audit_gates, "exit 3 unless reversals < 10 %, single-step macros < 25 %, goal in view > 90 %");
  std::string sheet_out;
  int per_task = 3, tile_px = 96;
  std::uint64_t sheet_seed = 0;
  auto* sheet = app.add_subcommand("sheet", "PNG contact sheet of a few examples of each task");
  sheet->add_option("dir", dir, "corpus directory")->required();
  sheet->add_option("--out", sheet_out, "PNG path")->required();
  sheet->add_option("--per-task", per_task, "examples per task")->capture_default_str();
  sheet->add_option("--tile-px", tile_px, "image tile side")->capture_default_str();
  sheet->add_option("--seed", sheet_seed, "which examples (shuffle seed)")->capture_default_str();
  std::string text_out;
  std::size_t text_max = static_cast<std::size_t>(-1);
  auto* text = app.add_subcommand("text", "every text segment of the corpus (tokenizer training input), one per line");
  text->add_option("dir", dir, "corpus directory")->required();
  text->add_option("--out", text_out, "text file")->required();
  text->add_option("--max-examples", text_max, "bounded mode: first N examples");
  CLI11_PARSE(app, argc, argv);
  try {
    if (*build) {
      const auto [a, b] = parse_range(scenes);
      cfg.scene_first = a;
      cfg.scene_last = b;
      if (!weights.empty()) parse_weights(weights, cfg);
      cfg.nav.view_px = cfg.statics.view_px = view_px;
      cfg.nav.current_px = current_px;
      cfg.nav.map_px = cfg.statics.map_px = map_px;
      cfg.statics.render_px = std::max(cfg.statics.render_px, view_px);
      cfg.nav.map_variant = cfg.statics.map_variant = tasks::parse_map_variant(map_variant);
      cfg.nav.expert = spatial::parse_expert_kind(expert_kind) == spatial::ExpertKind::legacy ? spatial::ExpertConfig::legacy()
                                                                                             : spatial::ExpertConfig{};
      if (!expert_json.empty()) {
        nlohmann::json j;
        try {
          j = nlohmann::json::parse(expert_json);
        } catch (const std::exception& e) {
          throw std::invalid_argument("--expert-config '" + expert_json + "' is not JSON: " + e.what());
        }
        cfg.nav.expert = data::expert_from_json(j);
      }
      cfg.progress = !quiet;
      const auto rep = data::build_corpus(cfg, out, &std::cerr);
      std::printf("built %zu examples in %.1f s: %.2f examples/s, %llu bytes/example (%d workers)\n", rep.examples,
                  rep.seconds, rep.examples / rep.seconds,
                  static_cast<unsigned long long>(rep.examples ? rep.bytes / rep.examples : 0), cfg.workers);
      for (const auto& [k, v] : rep.counts) std::printf("  %-7s %zu\n", k.c_str(), v);
      return 0;
    }
    if (*stats) return cmd_stats(dir);
    if (*audit) return cmd_audit(dir, audit_json, audit_gates);
    if (*sheet) return cmd_sheet(dir, sheet_out, per_task, tile_px, sheet_seed);
    if (*text) return cmd_text(dir, text_out, text_max);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "insightmap-data: %s\n", e.what());
    return 1;
  }
  return 0;
}
