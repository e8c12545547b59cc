#include "insightmap/train/optim.hpp"

#include <algorithm>
#include <cmath>

namespace insightmap::train {

float lr_at(int step, int total, float peak, int warmup, float min_ratio) {
  if (warmup > 0 && step < warmup) return peak * static_cast<float>(step + 1) / static_cast<float>(warmup);
  const double span = std::max(1, total - warmup - 1);
  const double p = std::clamp((step - warmup) / span, 0.0, 1.0);
  const double c = 0.5 * (1.0 + std::cos(M_PI * p));
  return static_cast<float>(peak * (min_ratio + (1.0 - min_ratio) * c));
}

}  // namespace insightmap::train
