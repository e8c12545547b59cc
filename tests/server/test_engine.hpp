// A test double of the model engine for the scheduler and end-to-end transport tests. It does not
// pretend to be a model: token counts follow the request's shape (text bytes / 4, 16 tokens per
// image), every token costs a fixed busy-wait (us_per_token, so batching and prefix caching change
// wall time the way they would with a real backbone), and the generated text is a deterministic
// function of the request so a test can check that a reply answers its own question.
//
//   nav     -> "move forward 50 cm" (step % 4 != 3) or "turn left 30 degrees"
//   qa/sqa  -> "re: <question>"
//   ground  -> "[1, 0.10, -0.20, 2.00, 0.40, 0.50, 0.60]" (box in view 1's camera frame)
//   imagine -> text "imagined", map = the session's map with inverted colours
#pragma once

#include "insightmap/server/engine.hpp"

#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace insightmap::server::test_support {

// What the engine was asked to do, for scheduler tests: one entry per prefill / decode call with
// the tasks it served and the thread count in force (Engine::set_threads; 0 = the default).
struct EngineCall {
  std::string kind;  // "prefill" or "decode"
  std::vector<Task> tasks;
  int threads = 0;
};
struct EngineLog {
  std::mutex m;
  std::vector<EngineCall> calls;
  std::vector<EngineCall> snapshot() {
    std::lock_guard<std::mutex> lock(m);
    return calls;
  }
};

struct TestEngineConfig {
  double us_per_token = 20.0;     // prefill cost per token; decode steps cost the same per step
  int tokens_per_view = 16;
  std::string checkpoint = "test-engine";
  std::shared_ptr<EngineLog> log;  // null: nothing recorded
  int load_ms = 0;                 // make_test_engine sleeps this long (a model load, for LOADING tests)
};

// Reads INSIGHTMAP_TEST_ENGINE_US_PER_TOKEN and INSIGHTMAP_TEST_ENGINE_LOAD_MS from the environment
// when set.
TestEngineConfig test_engine_config_from_env();

std::unique_ptr<Engine> make_test_engine(const TestEngineConfig& config);

}  // namespace insightmap::server::test_support
