// Fuzz target: the macro-action parser (tasks/actions.hpp parse_macro_action), which reads the
// model's action text at every navigation step. It promises never to throw (except bad_alloc).
//
// Properties: an accepted action has a type 0..3 and steps in [1, max_steps] (1 for stop), so
// format_macro_action() writes it, and that text parses back to the same action, unadjusted.
// The first byte picks the amount policy (snap / reject), the rest is the text.
#include "fuzz_util.hpp"

#include "insightmap/tasks/actions.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace fuzz = insightmap::fuzz;
  namespace tasks = insightmap::tasks;
  if (size < 1) return 0;
  tasks::ActionParseOptions options;
  options.amounts = data[0] & 1 ? tasks::AmountPolicy::reject : tasks::AmountPolicy::snap;
  const tasks::MacroConfig config;
  const auto p = tasks::parse_macro_action(fuzz::as_text(data + 1, size - 1), config, options);
  if (!p.ok) return 0;
  std::string text;
  try {
    text = tasks::format_macro_action(p.action, config);
  } catch (const std::invalid_argument& e) {
    fuzz::property_failed(std::string("format_macro_action refuses an action parse_macro_action accepted: ") + e.what());
  }
  const auto again = tasks::parse_macro_action(text, config, options);
  if (!again.ok || again.adjusted || !(again.action == p.action))
    fuzz::property_failed("parse_macro_action(format_macro_action(a)) != a for '" + text + "' (" + again.reason + ")");
  return 0;
}
