// Fuzz target: the ScanQA reader (data/public_formats.hpp read_scanqa), .json or .json.gz by the
// input's first bytes. std::runtime_error naming the file, item and field is the documented
// failure; anything else is a finding.
#include "fuzz_util.hpp"

#include "insightmap/data/public_formats.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static insightmap::fuzz::TempFile file("scanqa");
  const std::string path = file.write(data, size, insightmap::fuzz::json_suffix(data, size));
  try {
    (void)insightmap::data::read_scanqa(path);
  } catch (const std::runtime_error&) {
  }
  return 0;
}
