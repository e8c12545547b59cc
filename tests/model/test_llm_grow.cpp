// grow_depth: a deeper model computes exactly what its source computed (logits, flow predictions,
// losses), its inserted layers can learn, and it saves and reloads with the new depth.
#include "insightmap/model/bagel.hpp"
#include "insightmap/model/grow.hpp"
#include "test_llm_util.hpp"

#include <gtest/gtest.h>

#include <filesystem>

using namespace insightmap::model;
using namespace insightmap::model::testing;

namespace {

Bagel source_model() {
  Bagel m(tiny_config(16, 2));
  m.init_random(5, 0.2f, 0.1f);
  return m;
}

}  // namespace

TEST(LlmGrow, DeeperModelComputesWhatTheSourceComputed) {
  Bagel src = source_model();
  Bagel big = grow_depth(src, 5, 3);
  EXPECT_EQ(big.cfg.llm.num_hidden_layers, 5);
  EXPECT_EQ(big.cfg.vit.num_hidden_layers, 3);
  EXPECT_GT(big.params.total_floats(), src.params.total_floats());
  const PackedBatch b = pack(tiny_samples(src.cfg), src.cfg);
  TrainState a, g;
  const float la = src.forward_train(b, a);
  const float lg = big.forward_train(b, g);
  EXPECT_NEAR(lg, la, 1e-5f * std::max(1.0f, std::abs(la)));
  ASSERT_EQ(a.out.ce_logits.rows(), g.out.ce_logits.rows());
  ASSERT_GT(a.out.ce_logits.rows(), 0);
  ASSERT_GT(a.out.mse_preds.rows(), 0);
  EXPECT_LT((a.out.ce_logits - g.out.ce_logits).cwiseAbs().maxCoeff(), 1e-5f);
  EXPECT_LT((a.out.mse_preds - g.out.mse_preds).cwiseAbs().maxCoeff(), 1e-5f);
}

TEST(LlmGrow, InsertedLayersStartAsIdentityAndGetGradients) {
  Bagel src = source_model();
  Bagel big = grow_depth(src, 4, 2);
  // 2 -> 4: layers 0, 2 are the source's 0, 1; layers 1, 3 their copies with zero outputs.
  const auto& p = big.params;
  const auto norm = [&](const std::string& n) { return p.mat(p.at(n)).norm(); };
  EXPECT_GT(norm("language_model.model.layers.2.self_attn.o_proj.weight"), 0.0f);
  for (const char* n : {"language_model.model.layers.1.self_attn.o_proj.weight",
                        "language_model.model.layers.3.mlp.down_proj.weight",
                        "language_model.model.layers.3.mlp_moe_gen.down_proj.weight",
                        "language_model.model.layers.1.self_attn.o_proj_moe_gen.weight",
                        "vit_model.vision_model.encoder.layers.1.self_attn.out_proj.weight",
                        "vit_model.vision_model.encoder.layers.1.mlp.fc2.bias"})
    EXPECT_EQ(norm(n), 0.0f) << n;
  EXPECT_EQ((p.mat(p.at("language_model.model.layers.1.self_attn.q_proj.weight")) -
             src.params.mat(src.params.at("language_model.model.layers.0.self_attn.q_proj.weight")))
                .norm(),
            0.0f);
  const PackedBatch b = pack(tiny_samples(src.cfg), src.cfg);
  big.params.zero_grad();
  TrainState st;
  big.forward_train(b, st);
  big.backward_train(st);
  for (const char* n : {"language_model.model.layers.1.self_attn.o_proj.weight",
                        "language_model.model.layers.3.mlp.down_proj.weight",
                        "vit_model.vision_model.encoder.layers.1.mlp.fc2.weight"}) {
    const ParamId id = big.params.at(n);
    EXPECT_GT(ConstMatMap(big.params.grad(id), p.info(id).shape[0], p.info(id).shape[1]).norm(), 0.0f) << n;
  }
}

TEST(LlmGrow, SavesAndReloadsWithItsNewDepth) {
  const auto dir = std::filesystem::temp_directory_path() / "insightmap_test_grow";
  std::filesystem::remove_all(dir);
  Bagel big = grow_depth(source_model(), 3, 1);
  big.save(dir.string());
  Bagel back = Bagel::load(dir.string());
  EXPECT_EQ(back.cfg.llm.num_hidden_layers, 3);
  EXPECT_EQ(back.params.values(), big.params.values());
  std::filesystem::remove_all(dir);
}

TEST(LlmGrow, RefusesToShrink) {
  const Bagel src = source_model();
  try {
    grow_depth(src, 1, 1);
    FAIL() << "shrinking was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("llm_layers = 1"), std::string::npos) << e.what();
  }
  EXPECT_THROW(grow_depth(src, 2, 0), std::invalid_argument);
}
