#include "insightmap/model/config.hpp"

#include "insightmap/foundation/json_integer.hpp"

#include <cmath>
#include <cstdint>
#include <fstream>
#include <type_traits>

namespace insightmap::model {

namespace {

bool is_int(const nlohmann::json& v) { return foundation::fits_integer<int>(v); }

template <class T>
T field(const nlohmann::json& j, const char* section, const char* key) {
  if (!j.contains(key)) throw ConfigError(std::string("config: ") + section + "." + key + " is missing");
  const auto& v = j.at(key);
  bool in_range = true;
  if constexpr (std::is_same_v<T, int>) in_range = is_int(v);
  if constexpr (std::is_same_v<T, std::vector<int>>)
    if (v.is_array())
      for (const auto& e : v) in_range = in_range && is_int(e);
  if (!in_range)
    throw ConfigError(std::string("config: ") + section + "." + key + " = " + v.dump() + " is not an integer in [" +
                      std::to_string(INT32_MIN) + ", " + std::to_string(INT32_MAX) + "]");
  try {
    return j.at(key).get<T>();
  } catch (const std::exception&) {
    throw ConfigError(std::string("config: ") + section + "." + key + " has the wrong type: " + j.at(key).dump());
  }
}

template <class T>
T field_or(const nlohmann::json& j, const char* section, const char* key, T dflt) {
  if (!j.contains(key) || j.at(key).is_null()) return dflt;
  return field<T>(j, section, key);
}

void positive(int v, const char* name) {
  if (v <= 0) throw ConfigError(std::string("config: ") + name + " = " + std::to_string(v) + " must be > 0");
}

}  // namespace

BagelConfig BagelConfig::from_json(const nlohmann::json& j) {
  BagelConfig c;
  c.raw = j;
  for (const char* s : {"llm_config", "vit_config", "vae_config"})
    if (!j.contains(s) || !j.at(s).is_object()) throw ConfigError(std::string("config: section ") + s + " is missing");
  const auto& l = j.at("llm_config");
  c.llm.vocab_size = field<int>(l, "llm_config", "vocab_size");
  c.llm.hidden_size = field<int>(l, "llm_config", "hidden_size");
  c.llm.intermediate_size = field<int>(l, "llm_config", "intermediate_size");
  c.llm.num_hidden_layers = field<int>(l, "llm_config", "num_hidden_layers");
  c.llm.num_attention_heads = field<int>(l, "llm_config", "num_attention_heads");
  c.llm.num_key_value_heads = field_or<int>(l, "llm_config", "num_key_value_heads", c.llm.num_attention_heads);
  c.llm.rms_norm_eps = field_or<float>(l, "llm_config", "rms_norm_eps", 1e-6f);
  c.llm.rope_theta = field_or<float>(l, "llm_config", "rope_theta", 1e6f);
  c.llm.tie_word_embeddings = field_or<bool>(l, "llm_config", "tie_word_embeddings", false);
  c.llm.qk_norm = field_or<bool>(l, "llm_config", "qk_norm", true);
  c.llm.freeze_und = field_or<bool>(l, "llm_config", "freeze_und", false);
  positive(c.llm.vocab_size, "llm_config.vocab_size");
  positive(c.llm.hidden_size, "llm_config.hidden_size");
  positive(c.llm.intermediate_size, "llm_config.intermediate_size");
  positive(c.llm.num_hidden_layers, "llm_config.num_hidden_layers");
  positive(c.llm.num_attention_heads, "llm_config.num_attention_heads");
  positive(c.llm.num_key_value_heads, "llm_config.num_key_value_heads");
  if (c.llm.hidden_size % c.llm.num_attention_heads)
    throw ConfigError("config: llm_config.hidden_size " + std::to_string(c.llm.hidden_size) +
                      " is not divisible by num_attention_heads " + std::to_string(c.llm.num_attention_heads));
  if (c.llm.num_attention_heads % c.llm.num_key_value_heads)
    throw ConfigError("config: llm_config.num_attention_heads is not divisible by num_key_value_heads");
  if (c.llm.head_dim() % 2) throw ConfigError("config: llm head_dim must be even for RoPE");

  const auto& v = j.at("vit_config");
  c.vit.hidden_size = field<int>(v, "vit_config", "hidden_size");
  c.vit.intermediate_size = field<int>(v, "vit_config", "intermediate_size");
  c.vit.num_hidden_layers = field<int>(v, "vit_config", "num_hidden_layers");
  c.vit.num_attention_heads = field<int>(v, "vit_config", "num_attention_heads");
  c.vit.image_size = field<int>(v, "vit_config", "image_size");
  c.vit.patch_size = field<int>(v, "vit_config", "patch_size");
  c.vit.num_channels = field_or<int>(v, "vit_config", "num_channels", 3);
  c.vit.layer_norm_eps = field_or<float>(v, "vit_config", "layer_norm_eps", 1e-6f);
  positive(c.vit.hidden_size, "vit_config.hidden_size");
  positive(c.vit.num_attention_heads, "vit_config.num_attention_heads");
  positive(c.vit.patch_size, "vit_config.patch_size");
  if (c.vit.hidden_size % c.vit.num_attention_heads)
    throw ConfigError("config: vit_config.hidden_size is not divisible by num_attention_heads");

  const auto& a = j.at("vae_config");
  c.vae.ch = field<int>(a, "vae_config", "ch");
  c.vae.ch_mult = field<std::vector<int>>(a, "vae_config", "ch_mult");
  c.vae.num_res_blocks = field<int>(a, "vae_config", "num_res_blocks");
  c.vae.in_channels = field_or<int>(a, "vae_config", "in_channels", 3);
  c.vae.out_ch = field_or<int>(a, "vae_config", "out_ch", 3);
  c.vae.z_channels = field<int>(a, "vae_config", "z_channels");
  c.vae.scale_factor = field_or<float>(a, "vae_config", "scale_factor", 1.f);
  c.vae.shift_factor = field_or<float>(a, "vae_config", "shift_factor", 0.f);
  positive(c.vae.ch, "vae_config.ch");
  positive(c.vae.z_channels, "vae_config.z_channels");
  if (c.vae.ch_mult.empty()) throw ConfigError("config: vae_config.ch_mult is empty");
  // downsample() is 2^(len(ch_mult) - 1), an int.
  if (c.vae.ch_mult.size() > 16)
    throw ConfigError("config: vae_config.ch_mult has " + std::to_string(c.vae.ch_mult.size()) + " levels; at most 16");
  for (int m : c.vae.ch_mult)
    if (m <= 0 || (static_cast<long long>(c.vae.ch) * m) % 32)  // 64-bit: ch * m may overflow int
      throw ConfigError("config: vae_config ch*ch_mult = " + std::to_string(static_cast<long long>(c.vae.ch) * m) +
                        " must be a positive multiple of 32 (GroupNorm has 32 groups)");
  if (a.contains("downsample") && field<int>(a, "vae_config", "downsample") != c.vae.downsample())
    throw ConfigError("config: vae_config.downsample disagrees with 2^(len(ch_mult)-1)");

  c.latent_patch_size = field<int>(j, "top level", "latent_patch_size");
  c.max_latent_size = field<int>(j, "top level", "max_latent_size");
  c.vit_max_num_patch_per_side = field<int>(j, "top level", "vit_max_num_patch_per_side");
  c.timestep_shift = field_or<float>(j, "top level", "timestep_shift", 1.f);
  positive(c.latent_patch_size, "latent_patch_size");
  positive(c.max_latent_size, "max_latent_size");
  positive(c.vit_max_num_patch_per_side, "vit_max_num_patch_per_side");
  if (!j.contains("special_tokens")) throw ConfigError("config: special_tokens is missing");
  const auto& s = j.at("special_tokens");
  c.tokens.bos = field<int>(s, "special_tokens", "bos_token_id");
  c.tokens.eos = field<int>(s, "special_tokens", "eos_token_id");
  c.tokens.start_of_image = field<int>(s, "special_tokens", "start_of_image");
  c.tokens.end_of_image = field<int>(s, "special_tokens", "end_of_image");
  for (int t : {c.tokens.bos, c.tokens.eos, c.tokens.start_of_image, c.tokens.end_of_image})
    if (t < 0 || t >= c.llm.vocab_size)
      throw ConfigError("config: special token id " + std::to_string(t) + " outside the vocabulary of " +
                        std::to_string(c.llm.vocab_size));
  return c;
}

BagelConfig BagelConfig::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError("config: cannot open '" + path + "'");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw ConfigError("config: '" + path + "' is not valid JSON: " + e.what());
  }
  try {
    return from_json(j);
  } catch (const ConfigError& e) {
    throw ConfigError(std::string(e.what()) + " (in '" + path + "')");
  }
}

nlohmann::json BagelConfig::to_json() const {
  nlohmann::json j = raw.is_object() ? raw : nlohmann::json::object();
  auto& l = j["llm_config"];
  l["vocab_size"] = llm.vocab_size;
  l["hidden_size"] = llm.hidden_size;
  l["intermediate_size"] = llm.intermediate_size;
  l["num_hidden_layers"] = llm.num_hidden_layers;
  l["num_attention_heads"] = llm.num_attention_heads;
  l["num_key_value_heads"] = llm.num_key_value_heads;
  l["rms_norm_eps"] = llm.rms_norm_eps;
  l["rope_theta"] = llm.rope_theta;
  l["tie_word_embeddings"] = llm.tie_word_embeddings;
  l["qk_norm"] = llm.qk_norm;
  l["freeze_und"] = llm.freeze_und;
  l["hidden_act"] = "silu";
  l["layer_module"] = "Qwen2MoTDecoderLayer";
  auto& v = j["vit_config"];
  v["hidden_size"] = vit.hidden_size;
  v["intermediate_size"] = vit.intermediate_size;
  v["num_hidden_layers"] = vit.num_hidden_layers;
  v["num_attention_heads"] = vit.num_attention_heads;
  v["image_size"] = vit.image_size;
  v["patch_size"] = vit.patch_size;
  v["num_channels"] = vit.num_channels;
  v["layer_norm_eps"] = vit.layer_norm_eps;
  v["hidden_act"] = "gelu_pytorch_tanh";
  auto& a = j["vae_config"];
  a["ch"] = vae.ch;
  a["ch_mult"] = vae.ch_mult;
  a["num_res_blocks"] = vae.num_res_blocks;
  a["in_channels"] = vae.in_channels;
  a["out_ch"] = vae.out_ch;
  a["z_channels"] = vae.z_channels;
  a["downsample"] = vae.downsample();
  a["scale_factor"] = vae.scale_factor;
  a["shift_factor"] = vae.shift_factor;
  j["latent_patch_size"] = latent_patch_size;
  j["max_latent_size"] = max_latent_size;
  j["vit_max_num_patch_per_side"] = vit_max_num_patch_per_side;
  j["timestep_shift"] = timestep_shift;
  j["connector_act"] = "gelu_pytorch_tanh";
  j["special_tokens"] = {{"bos_token_id", tokens.bos},
                         {"eos_token_id", tokens.eos},
                         {"start_of_image", tokens.start_of_image},
                         {"end_of_image", tokens.end_of_image}};
  return j;
}

}  // namespace insightmap::model
