// Fuzz target: the model config parser (model/config.hpp, BagelConfig::from_json, what
// BagelConfig::load runs on a checkpoint's config.json once the text is JSON).
//
// The bytes are parsed as JSON first (nlohmann's parse_error is the harness's "not JSON", as
// load() turns it into a ConfigError); from_json must then fail only with ConfigError naming the
// field, and an accepted config must survive to_json() -> from_json().
#include "fuzz_util.hpp"

#include "insightmap/model/config.hpp"

#include <nlohmann/json.hpp>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace model = insightmap::model;
  const auto j = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  model::BagelConfig c;
  try {
    c = model::BagelConfig::from_json(j);
  } catch (const model::ConfigError&) {
    return 0;
  }
  try {
    (void)model::BagelConfig::from_json(c.to_json());
  } catch (const model::ConfigError& e) {
    insightmap::fuzz::property_failed(std::string("an accepted config does not reload from to_json(): ") + e.what());
  }
  return 0;
}
