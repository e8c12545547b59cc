#include "insightmap/model/grow.hpp"

#include <algorithm>
#include <cstring>
#include <regex>
#include <stdexcept>
#include <string>

namespace insightmap::model {

namespace {

// (layer-list prefix)(layer index).(rest of the name), for the decoder and the ViT.
const std::regex kLayer(R"(^(language_model\.model\.layers\.|vit_model\.vision_model\.encoder\.layers\.)(\d+)\.(.+)$)");

bool residual_output(const std::string& rest, bool vit) {
  if (vit) return rest.rfind("self_attn.out_proj.", 0) == 0 || rest.rfind("mlp.fc2.", 0) == 0;
  return rest.rfind("self_attn.o_proj", 0) == 0 || rest.rfind("mlp.down_proj.", 0) == 0 ||
         rest.rfind("mlp_moe_gen.down_proj.", 0) == 0;
}

void check(const char* what, int target, int have) {
  if (target < have)
    throw std::invalid_argument(std::string(what) + " = " + std::to_string(target) + " is fewer than the model's " +
                                std::to_string(have) + " layers; growth only adds layers");
}

}  // namespace

Bagel grow_depth(const Bagel& src, int llm_layers, int vit_layers) {
  check("llm_layers", llm_layers, src.cfg.llm.num_hidden_layers);
  check("vit_layers", vit_layers, src.cfg.vit.num_hidden_layers);
  BagelConfig cfg = src.cfg;
  cfg.llm.num_hidden_layers = llm_layers;
  cfg.vit.num_hidden_layers = vit_layers;
  Bagel dst(cfg);
  for (int id = 0; id < dst.params.size(); ++id) {
    const ParamInfo& info = dst.params.info(id);
    std::string name = info.name;
    bool zero = false;
    std::smatch m;
    if (std::regex_match(info.name, m, kLayer)) {
      const bool vit = m[1].str().rfind("vit_model", 0) == 0;
      const int i = std::stoi(m[2].str());
      const int old_n = vit ? src.cfg.vit.num_hidden_layers : src.cfg.llm.num_hidden_layers;
      const int new_n = vit ? vit_layers : llm_layers;
      const int j = static_cast<int>(static_cast<long long>(i) * old_n / new_n);
      const bool first_copy = i == 0 || static_cast<int>(static_cast<long long>(i - 1) * old_n / new_n) != j;
      zero = !first_copy && residual_output(m[3].str(), vit);
      name = m[1].str() + std::to_string(j) + "." + m[3].str();
    }
    const ParamId s = src.params.at(name);
    if (src.params.info(s).shape != info.shape)
      throw std::logic_error("grow_depth: " + info.name + " and its source " + name + " differ in shape");
    float* out = dst.params.value(id);
    if (zero) std::fill(out, out + info.size, 0.0f);
    else std::memcpy(out, src.params.value(s), info.size * sizeof(float));
    dst.params.set_trainable(id, src.params.info(s).trainable);
  }
  return dst;
}

}  // namespace insightmap::model
