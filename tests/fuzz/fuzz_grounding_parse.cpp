// Fuzz target: the grounding answer parser (tasks/grounding.hpp parse_grounding), which reads the
// model's box text for every grounding request. It promises never to throw (except bad_alloc).
//
// Properties: an accepted box has a frame >= 1 (<= num_frames when given), finite values and
// sizes >= 0, and is one format_grounding() can write; its text parses back to round_box(box).
// The first byte picks num_frames (0 = any), the rest is the text.
#include "fuzz_util.hpp"

#include "insightmap/tasks/grounding.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace fuzz = insightmap::fuzz;
  namespace tasks = insightmap::tasks;
  if (size < 1) return 0;
  tasks::GroundingParseOptions options;
  options.num_frames = data[0] % 32;
  const auto p = tasks::parse_grounding(fuzz::as_text(data + 1, size - 1), options);
  if (!p.ok) return 0;
  const auto& b = p.box;
  if (b.frame < 1 || (options.num_frames > 0 && b.frame > options.num_frames))
    fuzz::property_failed("parse_grounding accepted frame " + std::to_string(b.frame));
  if (!b.centre_cam.allFinite() || !b.size_cam.allFinite() || (b.size_cam.array() < 0.0f).any())
    fuzz::property_failed("parse_grounding accepted a non-finite value or a negative size");
  std::string text;
  try {
    text = tasks::format_grounding(b);
  } catch (const std::invalid_argument& e) {
    fuzz::property_failed(std::string("format_grounding refuses a box parse_grounding accepted: ") + e.what());
  }
  const auto again = tasks::parse_grounding(text, options);
  const auto want = tasks::round_box(b);
  if (!again.ok || again.box.frame != want.frame || again.box.centre_cam != want.centre_cam ||
      again.box.size_cam != want.size_cam)
    fuzz::property_failed("parse_grounding(format_grounding(b)) != round_box(b) for '" + text + "' (" + again.reason + ")");
  return 0;
}
