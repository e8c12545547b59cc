// Fuzz target: the PLY reader (spatial/ply.hpp read_ply: ASCII, binary little- and big-endian,
// any property order), which reads every scene mesh the tools and the data builder load.
//
// std::runtime_error naming the file is the documented failure. An accepted mesh must be one the
// renderer and the TSDF can use: one colour per vertex, one instance id per face, every triangle's
// indices inside the vertex list.
#include "fuzz_util.hpp"

#include "insightmap/spatial/ply.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace fuzz = insightmap::fuzz;
  static fuzz::TempFile file("ply");
  const std::string path = file.write(data, size, ".ply");
  insightmap::spatial::Scene scene;
  try {
    insightmap::spatial::read_ply(path, scene);
  } catch (const std::runtime_error&) {
    return 0;
  }
  if (scene.colours.size() != scene.vertices.size()) fuzz::property_failed("read_ply: colours and vertices differ in count");
  if (scene.face_instance.size() != scene.triangles.size())
    fuzz::property_failed("read_ply: face_instance and triangles differ in count");
  const auto n = static_cast<int>(scene.vertices.size());
  for (const auto& t : scene.triangles)
    if ((t.array() < 0).any() || (t.array() >= n).any())
      fuzz::property_failed("read_ply: a triangle index lies outside the " + std::to_string(n) + " vertices");
  return 0;
}
