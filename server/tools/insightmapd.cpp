// insightmapd: the long-running InsightMap server (docs/server.md), serving a BAGEL checkpoint
// through the BAGEL engine (server/bagel_engine.hpp).
#include "insightmap/server/bagel_engine.hpp"
#include "insightmap/server/log.hpp"
#include "insightmap/server/server.hpp"

#include <filesystem>

int main(int argc, char** argv) {
  using namespace insightmap::server;
  EngineFactory factory = [](const ServerConfig& config, const std::string& checkpoint) -> std::unique_ptr<Engine> {
    // --random-init: a randomly initialised checkpoint, written once (an existing one is served as is,
    // so a restart or a reload serves the same weights).
    if (!config.random_init.empty() && !std::filesystem::exists(std::filesystem::path(checkpoint) / "model.safetensors")) {
      write_random_checkpoint(config.random_init, checkpoint);
      log_event("info", "random_checkpoint", {{"checkpoint", checkpoint}, {"model_config", config.random_init}});
    }
    BagelEngineOptions options;
    options.decode_weights = config.decode_weights;
    return make_bagel_engine(checkpoint, options);
  };
  return run_insightmapd(argc, argv, factory, "BAGEL (model/ + tasks/ layouts, prefix KV cache, batched decode)");
}
