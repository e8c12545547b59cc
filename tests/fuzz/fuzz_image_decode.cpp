// Fuzz target: the image decoding of protocol/wire.hpp, decode_rgb and decode_depth, which every
// frame and every uploaded view passes through at the server's edge.
//
// Input: byte 0 the wire encoding (any value, so unknown encodings are tried too), bytes 1-2 and
// 3-4 the message's width and height (little-endian; 0 = "take the header's"), the rest the
// image bytes. The limits are the server's default 1024 x 1024.
//
// Properties besides "no crash, no UB, no leak, no allocation past the malloc limit": errors are
// FieldErrors under the field given; a decoded image has the promised type, a size within the
// limits and equal to a non-zero width/height of the message, and depth holds no NaN, Inf or
// negative metres.
#include "fuzz_util.hpp"

#include "insightmap/protocol/wire.hpp"

#include <opencv2/core.hpp>

#include <cmath>

namespace {

namespace fuzz = insightmap::fuzz;
namespace protocol = insightmap::protocol;
namespace wire = insightmap::wire;

const protocol::ImageLimits kLimits{1024, 1024};

void check_decoded(const cv::Mat& m, int type, const wire::Image& image, const char* what) {
  if (m.type() != type) fuzz::property_failed(std::string(what) + ": wrong cv::Mat type " + std::to_string(m.type()));
  if (m.cols < 1 || m.rows < 1 || m.cols > kLimits.max_width || m.rows > kLimits.max_height)
    fuzz::property_failed(std::string(what) + ": decoded size " + std::to_string(m.cols) + "x" +
                          std::to_string(m.rows) + " is outside 1x1..1024x1024");
  if ((image.width() && image.width() != static_cast<uint32_t>(m.cols)) ||
      (image.height() && image.height() != static_cast<uint32_t>(m.rows)))
    fuzz::property_failed(std::string(what) + ": decoded size differs from the message's width/height");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 5) return 0;
  wire::Image image;
  image.encoding(static_cast<wire::ImageEncoding>(data[0]));
  image.width(static_cast<uint32_t>(data[1] | (data[2] << 8)));
  image.height(static_cast<uint32_t>(data[3] | (data[4] << 8)));
  image.data().assign(data + 5, data + size);

  try {
    const cv::Mat rgb = protocol::decode_rgb(image, "img", kLimits);
    check_decoded(rgb, CV_8UC3, image, "decode_rgb");
  } catch (const protocol::FieldError& e) {
    if (e.field.rfind("img.", 0) != 0) fuzz::property_failed("decode_rgb names field '" + e.field + "'");
  }
  try {
    const cv::Mat depth = protocol::decode_depth(image, "img", kLimits);
    check_decoded(depth, CV_32FC1, image, "decode_depth");
    for (int v = 0; v < depth.rows; ++v)
      for (int u = 0; u < depth.cols; ++u) {
        const float z = depth.at<float>(v, u);
        if (!std::isfinite(z) || z < 0.0f) fuzz::property_failed("decode_depth returned a NaN/Inf/negative depth");
      }
  } catch (const protocol::FieldError& e) {
    if (e.field.rfind("img.", 0) != 0) fuzz::property_failed("decode_depth names field '" + e.field + "'");
  }
  return 0;
}
