// Fuzz target: the SQA3D reader (data/public_formats.hpp read_sqa3d), which joins a questions file
// with an annotations file on question_id.
//
// Input: the questions file's bytes, a NUL byte, the annotations file's bytes (without a NUL both
// files get the whole input). std::runtime_error naming the file, item and field is the
// documented failure; anything else is a finding.
#include "fuzz_util.hpp"

#include "insightmap/data/public_formats.hpp"

#include <algorithm>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static insightmap::fuzz::TempFile questions("sqa3d-questions"), annotations("sqa3d-annotations");
  const uint8_t* end = data + size;
  const uint8_t* nul = std::find(data, end, uint8_t{0});
  const uint8_t* a = nul == end ? data : nul + 1;
  const size_t q_size = static_cast<size_t>(nul - data), a_size = static_cast<size_t>(end - a);
  const std::string q_path = questions.write(data, nul == end ? size : q_size, ".json");
  const std::string a_path = annotations.write(a, a_size, ".json");
  try {
    (void)insightmap::data::read_sqa3d(q_path, a_path);
  } catch (const std::runtime_error&) {
  }
  return 0;
}
