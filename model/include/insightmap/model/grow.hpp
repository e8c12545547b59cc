// Function-preserving depth growth of a trained Bagel (issue 17: "widen the model if it plateaus").
//
// grow_depth(src, llm_layers, vit_layers) returns a model with more decoder layers (both MoT
// branches) and/or more ViT encoder layers whose outputs equal src's (to float rounding):
// new layer i takes its weights from source layer j = floor(i * old / new), so each source layer is
// followed by (new / old - 1) or so copies of itself; every copy after the first has its residual
// output projections zeroed (decoder: self_attn.o_proj, mlp.down_proj and their _moe_gen twins;
// ViT: self_attn.out_proj and mlp.fc2, weights and biases), which makes it the identity on the
// residual stream until training moves those projections. Every other tensor (embeddings, heads,
// norms, connector, VAE adapters, frozen tables) is copied by name.
//
// Only depth grows: widening would change every RMSNorm / LayerNorm statistic. Throws
// std::invalid_argument naming the bad count when a target is smaller than src's layer count.
#pragma once

#include "insightmap/model/bagel.hpp"

namespace insightmap::model {

Bagel grow_depth(const Bagel& src, int llm_layers, int vit_layers);

}  // namespace insightmap::model
