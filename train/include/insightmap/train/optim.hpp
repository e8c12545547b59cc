#pragma once
// The trainer's optimiser: model::AdamW (torch.optim.AdamW update, state export/restore for
// --resume), and the learning-rate schedule (linear warm-up, cosine decay).

#include "insightmap/model/adamw.hpp"

namespace insightmap::train {

// lr(step) for optimiser step `step` (0-based) of a stage of `total` steps:
//   step < warmup: peak * (step + 1) / warmup
//   else:          peak * (min + (1 - min) * 0.5 * (1 + cos(pi * p))),
//                  p = (step - warmup) / max(1, total - warmup - 1), clamped to [0, 1]
// so the last step of the stage runs at peak * min_ratio.
float lr_at(int step, int total, float peak, int warmup, float min_ratio);

using AdamW = model::AdamW;

}  // namespace insightmap::train
