// Fuzz target: a sample on insightmap/request or insightmap/frames, as the DataReader hands it to
// the type support — CDR bytes, encapsulation header first — deserialised into wire::Request, then
// what the server's endpoint does with a request before anything reaches the scheduler and that
// can run without DDS: text fields checked as the tokenizer would take them, the frame of observe
// and the views of upload_scene decoded and validated (protocol/wire.hpp), the poses converted.
//
// Server::handle itself is not driven: every answer goes out through Server::reply, which writes
// to the DdsTransport (there is no in-process reply sink), and the endpoint's own checks
// (check_text, camera_from_wire) are file-local in server/src/server.cpp. What is checked here is
// the public functions the endpoint calls, with the field prefixes it passes.
//
// Properties besides "no crash, no UB, no leak": a FieldError names a field under the prefix it
// was given (a client is never told a field that does not exist), and a request that deserialised
// serialises back to bytes that deserialise to the same request.
#include "fuzz_util.hpp"

#include "insightmap/model/tokenizer.hpp"
#include "insightmap/protocol/wire.hpp"
#include "insightmap/wire/insightmapPubSubTypes.h"

#include <fastcdr/exceptions/Exception.h>

#include <cstring>
#include <vector>

namespace {

namespace fuzz = insightmap::fuzz;
namespace protocol = insightmap::protocol;
namespace wire = insightmap::wire;
using eprosima::fastrtps::rtps::SerializedPayload_t;

// The server's defaults (server/include/insightmap/server/config.hpp): max_image_px 1024 per side,
// scene.max_upload_views 64 (more views are refused before any is decoded).
constexpr std::size_t kMaxUploadViews = 64;
const protocol::ImageLimits kLimits{1024, 1024};

// Runs one conversion; a FieldError must name a field under `prefix`.
template <class F>
void expect_field_error_under(const std::string& prefix, F&& convert) {
  try {
    convert();
  } catch (const protocol::FieldError& e) {
    if (e.field.rfind(prefix, 0) != 0)
      fuzz::property_failed("FieldError names '" + e.field + "', not a field under '" + prefix + "': " + e.what());
  }
}

void check_text(const std::string& text) { (void)insightmap::model::invalid_utf8_offset(text); }

void check_frame(const wire::Image& rgb, const wire::Image& depth, const wire::Pose& pose, const std::string& field) {
  expect_field_error_under(field + ".rgb", [&] { (void)protocol::decode_rgb(rgb, field + ".rgb", kLimits); });
  expect_field_error_under(field + ".depth", [&] { (void)protocol::decode_depth(depth, field + ".depth", kLimits); });
  expect_field_error_under(field + ".T_world_cam",
                           [&] { (void)protocol::pose_from_wire(pose, field + ".T_world_cam"); });
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  wire::RequestPubSubType type;
  SerializedPayload_t payload(static_cast<uint32_t>(size));
  if (size) std::memcpy(payload.data, data, size);
  payload.length = static_cast<uint32_t>(size);
  wire::Request req;
  // NotEnoughMemoryException (a truncated sample) is caught inside and returns false; anything
  // else the CDR reader throws (BadParamException: an unknown encapsulation) propagates out of the
  // type support into DataReader::take_next_sample, so it is expected here only as fastcdr's own
  // exception type.
  try {
    if (!type.deserialize(&payload, &req)) return 0;
  } catch (const eprosima::fastcdr::exception::Exception&) {
    return 0;
  }

  check_text(req.id().client_id());
  check_text(req.open_session().instruction());
  check_text(req.qa().question());
  check_text(req.qa().situation());
  check_text(req.ground().description());
  check_text(req.imagine().action_text());
  try {
    (void)protocol::reply_filter_parameter(req.id().client_id());
  } catch (const std::invalid_argument&) {
  }

  const auto& f = req.observe().frame();
  check_frame(f.rgb(), f.depth(), f.T_world_cam(), "observe.frame");
  const auto& views = req.upload_scene().views();
  for (std::size_t i = 0; i < views.size() && i < kMaxUploadViews; ++i) {
    const auto& v = views[i];
    check_frame(v.rgb(), v.depth(), v.T_world_cam(), "upload_scene.views[" + std::to_string(i) + "]");
  }

  // Round trip: what deserialised serialises, and reads back as the same request (compared as
  // bytes, since a NaN in a pose never equals itself).
  SerializedPayload_t first(type.getSerializedSizeProvider(&req)());
  if (!type.serialize(&req, &first)) fuzz::property_failed("a deserialised request does not serialise");
  wire::Request back;
  if (!type.deserialize(&first, &back)) fuzz::property_failed("a serialised request does not deserialise");
  SerializedPayload_t second(type.getSerializedSizeProvider(&back)());
  if (!type.serialize(&back, &second) || second.length != first.length ||
      std::memcmp(first.data, second.data, first.length) != 0)
    fuzz::property_failed("serialise(deserialise(serialise(request))) differs from serialise(request)");
  return 0;
}
