// Fuzz target: the task config parser (tasks/config.hpp, task_config_from_json: a checkpoint's
// task.json, a training config's "task" section, the evaluation harness's overrides).
//
// The bytes are parsed as JSON first (not JSON: the harness skips it, as the callers' readers
// report it); task_config_from_json must fail only with std::invalid_argument naming the key, and
// an accepted config must survive task_config_to_json() -> task_config_from_json() unchanged.
#include "fuzz_util.hpp"

#include "insightmap/tasks/config.hpp"

#include <nlohmann/json.hpp>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace tasks = insightmap::tasks;
  const auto j = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  tasks::TaskConfig c;
  try {
    c = tasks::task_config_from_json(j);
  } catch (const std::invalid_argument&) {
    return 0;
  }
  try {
    const auto back = tasks::task_config_from_json(tasks::task_config_to_json(c));
    if (back.to_string() != c.to_string())
      insightmap::fuzz::property_failed("task config changes through to_json/from_json:\n" + c.to_string() +
                                        "---\n" + back.to_string());
  } catch (const std::invalid_argument& e) {
    insightmap::fuzz::property_failed(std::string("an accepted task config does not reload: ") + e.what());
  }
  return 0;
}
