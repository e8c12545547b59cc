// Fuzz target: the safetensors reader (model/safetensors.hpp), which opens every checkpoint a
// server loads or reloads. The input is written to a file (the reader maps a path), opened, and
// every tensor it accepted is read the way the model reads it: float tensors through f32() and,
// when 1-D or 2-D, mat(); integer tensors through i64().
//
// SafetensorsError (a std::runtime_error) is the documented failure; anything else is a finding.
// Reading an accepted tensor must not fail except for the documented wrong-kind errors.
#include "fuzz_util.hpp"

#include "insightmap/model/safetensors.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace model = insightmap::model;
  static insightmap::fuzz::TempFile file("safetensors");
  const std::string path = file.write(data, size, ".safetensors");
  try {
    const auto f = model::SafetensorsFile::open(path);
    for (const auto& name : f.names()) {
      const auto& info = f.info(name);
      if (info.dtype == model::DType::I64 || info.dtype == model::DType::I32) {
        (void)f.i64(name);
      } else {
        (void)f.f32(name);
        if (info.shape.size() == 1 || info.shape.size() == 2) (void)f.mat(name);
      }
    }
    (void)f.metadata();
  } catch (const model::SafetensorsError&) {
  }
  return 0;
}
