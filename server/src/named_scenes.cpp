// Named scenes the server can build itself: "procedural:<seed>" = the generated apartment of the
// corpus (spatial/procedural.hpp) in the corpus' simulator, its candidate views rendered exactly as
// the corpus renders them (data::render_candidate_frames). SceneStore then builds the scene from
// these RGB-D frames with the shared scene builder, as it builds an upload.
#include "insightmap/server/sessions.hpp"

#include "insightmap/data/navigation.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/spatial/simulator.hpp"

#include <stdexcept>

namespace insightmap::server {

std::vector<data::SceneFrame> render_named_scene(const std::string& name, const data::StaticConfig& statics,
                                                 float* floor_z) {
  const std::string prefix = "procedural:";
  if (name.rfind(prefix, 0) != 0)
    throw std::invalid_argument("upload_scene.scene_name: unknown scene '" + name + "'; known: procedural:<seed>");
  std::uint64_t seed = 0;
  try {
    std::size_t used = 0;
    seed = std::stoull(name.substr(prefix.size()), &used);
    if (used != name.size() - prefix.size()) throw std::invalid_argument("trailing characters");
  } catch (const std::exception&) {
    throw std::invalid_argument("upload_scene.scene_name: '" + name + "' needs a decimal seed after 'procedural:'");
  }
  const spatial::Scene scene = spatial::generate_apartment(seed);
  // The corpus' simulator (data/src/corpus.cpp generate_scene): its grid and camera height place
  // the candidate views.
  const spatial::Simulator sim(scene, data::nav_simulator_config(data::NavConfig{}));
  *floor_z = sim.navgrid().floor_z();
  try {
    return data::render_candidate_frames(sim, statics);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error("procedural scene " + std::to_string(seed) + ": " + e.what());
  }
}

}  // namespace insightmap::server
