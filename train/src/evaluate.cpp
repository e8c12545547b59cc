// Periodic held-out evaluation: greedy decoding of the target text of held-out examples through
// the serving path (tasks::prefill_segments + model::generate_text), scored with eval/ metrics.
#include "insightmap/train/trainer.hpp"

#include "insightmap/eval/ground.hpp"
#include "insightmap/eval/qa.hpp"
#include "insightmap/eval/text.hpp"
#include "insightmap/model/inference.hpp"
#include "insightmap/tasks/actions.hpp"
#include "insightmap/tasks/grounding.hpp"
#include "insightmap/tasks/packed_adapter.hpp"

namespace insightmap::train {

namespace {
// Decoded replies are byte strings (a byte-level BPE can emit invalid UTF-8, an untrained model
// often does); the QA metrics require UTF-8, so every byte that does not start a sequence
// eval::utf8_decode accepts becomes '?' (as the harness does with its replies).
std::string valid_utf8(const std::string& s) {
  std::string out;
  std::size_t i = 0;
  while (i < s.size()) {
    const auto c = static_cast<unsigned char>(s[i]);
    const std::size_t n = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xE ? 3 : (c >> 3) == 0x1E ? 4 : 0;
    bool ok = n > 0 && i + n <= s.size();
    if (ok) {
      try {
        eval::utf8_decode(std::string_view(s).substr(i, n));
      } catch (const std::invalid_argument&) {
        ok = false;
      }
    }
    if (ok) out.append(s, i, n), i += n;
    else out += '?', ++i;
  }
  return out;
}
}  // namespace

// The context up to its target, prefilled as the server prefills it, then greedy decoding.
std::string Trainer::decode_answer(const tasks::Context& c, int max_new_tokens) const {
  const tasks::ModelInputs inputs{&bagel_cfg_, tok_.get(), vae_.get()};
  tasks::AdapterOptions ao;
  ao.posterior_mean = true;  // as the server encodes
  model::KvCache cache = model::make_cache(*model_, 512);
  tasks::prefill_segments(*model_, cache, c, 0, c.target_begin, inputs, ao);
  model::SamplingOptions so;
  so.max_new_tokens = max_new_tokens;
  return tok_->decode(model::generate_text(*model_, cache, so).ids, true);
}

NavProbeScore Trainer::probe(const std::vector<std::size_t>& states) {
  std::vector<tasks::MacroAction> expert;
  std::vector<std::optional<tasks::MacroAction>> predicted;
  for (const std::size_t i : states) {
    const data::Example ex = corpus_->get(i);
    if (ex.task != tasks::TaskKind::navigation)
      throw std::logic_error("probe: corpus example " + std::to_string(i) + " ('" + ex.id + "') is not navigation");
    // 16 new tokens hold any macro-action text ("move forward 75 cm" and <|im_end|>), as in DAgger.
    const auto p = tasks::parse_macro_action(decode_answer(context_of(ex), 16), task_cfg_.macro);
    expert.push_back(ex.action);
    predicted.push_back(p.ok ? std::optional<tasks::MacroAction>(p.action) : std::nullopt);
  }
  return score_nav_probe(expert, predicted, task_cfg_.macro);
}

EvalResult Trainer::evaluate(int count) {
  EvalResult r;
  std::vector<eval::QaReference> refs;
  std::vector<eval::QaPrediction> preds;
  int nav_ok = 0, ground_ok = 0;
  for (int k = 0; k < count && k < static_cast<int>(heldout_.size()); ++k) {
    const data::Example ex = corpus_->get(heldout_[k]);
    const std::string text = decode_answer(context_of(ex), 48);
    switch (ex.task) {
      case tasks::TaskKind::navigation: {
        const auto p = tasks::parse_macro_action(text, task_cfg_.macro);
        nav_ok += p.ok && p.action == ex.action;
        ++r.nav;
        break;
      }
      case tasks::TaskKind::qa:
      case tasks::TaskKind::situated_qa:
        refs.push_back({ex.id, ex.answers});
        preds.push_back({ex.id, valid_utf8(text)});
        ++r.qa;
        break;
      case tasks::TaskKind::grounding: {
        tasks::GroundingParseOptions go;
        go.num_frames = static_cast<int>(ex.views.size());
        const auto p = tasks::parse_grounding(text, go);
        ++r.ground;
        if (!p.ok || p.box.frame != ex.box.frame) break;
        const auto& a = p.box;
        const auto& b = ex.box;
        const eval::Box3 pa{a.centre_cam.x(), a.centre_cam.y(), a.centre_cam.z(),
                            a.size_cam.x(),   a.size_cam.y(),   a.size_cam.z()};
        const eval::Box3 pb{b.centre_cam.x(), b.centre_cam.y(), b.centre_cam.z(),
                            b.size_cam.x(),   b.size_cam.y(),   b.size_cam.z()};
        ground_ok += eval::box_iou(pa, pb) >= 0.25;
        break;
      }
    }
  }
  r.nav_action_acc = r.nav ? static_cast<double>(nav_ok) / r.nav : 0;
  r.ground_acc25 = r.ground ? static_cast<double>(ground_ok) / r.ground : 0;
  if (!refs.empty()) r.qa_em = eval::evaluate_exact_match(refs, preds, eval::QaPipeline::kLeo).em;
  return r;
}

}  // namespace insightmap::train
