// Fuzz target: the R2R-CE / RxR-CE episode reader (data/public_formats.hpp read_vln_episodes,
// which runs spatial::read_episodes and then reads RxR's instruction fields), on .json and, for
// inputs that start with gzip's magic, .json.gz files.
//
// std::runtime_error / std::invalid_argument naming the file, item and field are the documented
// failures; anything else is a finding.
#include "fuzz_util.hpp"

#include "insightmap/data/public_formats.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static insightmap::fuzz::TempFile file("vln");
  const std::string path = file.write(data, size, insightmap::fuzz::json_suffix(data, size));
  try {
    (void)insightmap::data::read_vln_episodes(path);
  } catch (const std::runtime_error&) {
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
