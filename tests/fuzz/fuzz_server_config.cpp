// Fuzz target: the server config parser (server/config.hpp, ServerConfig::from_json, what
// ServerConfig::load and insightmapd --config run once the text is JSON), then validate(), which
// the Server constructor runs.
//
// The bytes are parsed as JSON first (not JSON: skipped, as load() reports it); from_json and
// validate must fail only with std::invalid_argument / std::runtime_error naming the key, and an
// accepted config must survive to_json() -> from_json().
#include "fuzz_util.hpp"

#include "insightmap/server/config.hpp"

#include <nlohmann/json.hpp>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace server = insightmap::server;
  const auto j = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  server::ServerConfig c;
  try {
    c = server::ServerConfig::from_json(j);
    c.validate();
  } catch (const std::invalid_argument&) {
    return 0;
  } catch (const std::runtime_error&) {
    return 0;
  }
  try {
    server::ServerConfig::from_json(c.to_json()).validate();
  } catch (const std::exception& e) {
    insightmap::fuzz::property_failed(std::string("an accepted server config does not reload from to_json(): ") + e.what());
  }
  return 0;
}
