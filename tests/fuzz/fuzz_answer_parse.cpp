// Fuzz target: the QA answer extraction (tasks/layout.hpp answer_from_output), which turns the
// model's output into the answer of every QA / situated-QA reply. It promises never to throw and
// to remove only surrounding whitespace, quotes and a trailing "<|im_end|>", so the answer is
// always a piece of the output; that is checked here.
#include "fuzz_util.hpp"

#include "insightmap/tasks/layout.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text = insightmap::fuzz::as_text(data, size);
  const std::string answer = insightmap::tasks::answer_from_output(text);
  if (text.find(answer) == std::string_view::npos)
    insightmap::fuzz::property_failed("answer_from_output returned text that is not part of its input");
  return 0;
}
