// loss.length_reweight = "split": every answer split's CE tokens share one unit of weight.
#include "insightmap/train/trainer.hpp"

#include <stdexcept>

namespace insightmap::train {

void share_ce_weight_per_split(model::PackedBatch& b, const std::vector<const tasks::Context*>& contexts,
                               const tasks::ModelInputs& in) {
  // pack() emits CE tokens in sequence order: per loss text split its ids + <|im_end|>, i.e. the
  // split's token count (ids + both wrappers) minus one.
  std::size_t k = 0;
  for (std::size_t ci = 0; ci < contexts.size(); ++ci) {
    const tasks::Context* c = contexts[ci];
    const std::vector<int> counts = tasks::segment_token_counts(*c, in);
    for (std::size_t si = 0; si < c->segments.size(); ++si) {
      const tasks::Segment& s = c->segments[si];
      if (s.kind != tasks::SegmentKind::text || !s.loss) continue;
      const int n = counts[si] - 1;
      if (n < 1 || k + static_cast<std::size_t>(n) > b.ce_weights.size())
        throw std::logic_error("share_ce_weight_per_split: split " + std::to_string(si) + " of context " +
                               std::to_string(ci) + " has " + std::to_string(n) + " CE tokens, " +
                               std::to_string(b.ce_weights.size() - k) + " left in the batch");
      for (int j = 0; j < n; ++j, ++k) b.ce_weights[k] /= static_cast<float>(n);
    }
  }
  if (k != b.ce_weights.size())
    throw std::logic_error("share_ce_weight_per_split: the contexts' loss splits hold " + std::to_string(k) +
                           " CE tokens, the batch " + std::to_string(b.ce_weights.size()));
}

}  // namespace insightmap::train
