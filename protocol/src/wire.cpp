#include "insightmap/protocol/wire.hpp"

#include "insightmap/protocol/dds.hpp"
#include "insightmap/wire/insightmapTypeObject.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cctype>
#include <cstdint>
#include <cmath>
#include <mutex>
#include <cstring>

namespace insightmap::protocol {

QosSet qos_set(const std::string& name) {
  QosSet q;
  q.name = name;
  if (name == "localhost") {
    // One host: everything reliable (shared memory makes that cheap), frames included, so tests
    // are deterministic.
    q.xml_path = qos_profile_path("localhost");
    q.extra_xml = {qos_profile_path("endpoints")};
    q.participant = "insightmap_localhost";
    q.request_writer = q.frames_writer = "insightmap_request_writer";
    q.request_reader = q.frames_reader = "insightmap_request_reader";
    q.reply_writer = "insightmap_reply_writer";
    q.reply_reader = "insightmap_reply_reader";
  } else if (name == "robot_wifi") {
    q.xml_path = qos_profile_path("robot_wifi");
    q.participant = "insightmap_robot_wifi";
    q.request_writer = "insightmap_wifi_reliable_writer";
    q.reply_writer = "insightmap_wifi_reply_writer";
    q.request_reader = q.reply_reader = "insightmap_wifi_reliable_reader";
    q.frames_writer = "insightmap_wifi_frames_writer";
    q.frames_reader = "insightmap_wifi_frames_reader";
  } else {
    throw std::invalid_argument("unknown QoS set '" + name + "'; known: localhost, robot_wifi");
  }
  return q;
}

void load_qos_set(const QosSet& qos) {
  load_profiles(qos.xml_path);
  for (const auto& x : qos.extra_xml) load_profiles(x);
}

namespace {

void check_size(const wire::Image& image, const std::string& field, const ImageLimits& limits) {
  const std::string size = std::to_string(image.width()) + "x" + std::to_string(image.height());
  if (image.width() == 0 || image.height() == 0)
    throw FieldError(field + (image.width() == 0 ? ".width" : ".height"),
                     "raw images need width and height (got " + size + ")");
  const bool wide = image.width() > static_cast<uint32_t>(limits.max_width);
  if (wide || image.height() > static_cast<uint32_t>(limits.max_height))
    throw FieldError(field + (wide ? ".width" : ".height"), size + " exceeds the limit " +
                                                               std::to_string(limits.max_width) + "x" +
                                                               std::to_string(limits.max_height));
}

void check_raw_bytes(const wire::Image& image, const std::string& field, size_t bytes_per_pixel) {
  const size_t want = static_cast<size_t>(image.width()) * image.height() * bytes_per_pixel;
  if (image.data().size() != want)
    throw FieldError(field + ".data", "has " + std::to_string(image.data().size()) + " bytes; " +
                                          std::to_string(image.width()) + "x" + std::to_string(image.height()) +
                                          "x" + std::to_string(bytes_per_pixel) + " needs " + std::to_string(want));
}

std::string hex_prefix(const std::vector<uint8_t>& b) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (std::size_t i = 0; i < std::min<std::size_t>(b.size(), 8); ++i) {
    if (i) out += ' ';
    out += digits[b[i] >> 4];
    out += digits[b[i] & 15];
  }
  return out;
}

std::uint32_t be32(const uint8_t* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | std::uint32_t{p[3]};
}

bool is_png(const std::vector<uint8_t>& b) {
  static const uint8_t sig[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  return b.size() >= 8 && std::memcmp(b.data(), sig, 8) == 0;
}
bool is_jpeg(const std::vector<uint8_t>& b) { return b.size() >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF; }

// The size a PNG declares: its first chunk must be IHDR (PNG spec 5.2), width and height at bytes 16..23.
cv::Size png_header_size(const std::vector<uint8_t>& b, const std::string& field) {
  if (b.size() < 24 || be32(b.data() + 8) != 13 || std::memcmp(b.data() + 12, "IHDR", 4) != 0)
    throw FieldError(field + ".data", "has a PNG signature but no IHDR header in its first 24 bytes (" +
                                          std::to_string(b.size()) + " bytes in all)");
  const std::uint32_t w = be32(b.data() + 16), h = be32(b.data() + 20);
  // PNG allows up to 2^31-1; anything over the limit is refused below, so clamp for the int.
  return {static_cast<int>(std::min<std::uint32_t>(w, 0x7FFFFFFFu)), static_cast<int>(std::min<std::uint32_t>(h, 0x7FFFFFFFu))};
}

// The size a JPEG declares in its first frame header (SOF0..SOF15 but DHT C4, JPG C8, DAC CC),
// walking the marker segments from SOI. Scan data (SOS) or EOI before any SOF is refused.
cv::Size jpeg_header_size(const std::vector<uint8_t>& b, const std::string& field) {
  std::size_t i = 2;
  while (i < b.size()) {
    if (b[i] != 0xFF)
      throw FieldError(field + ".data", "JPEG: expected a marker at byte " + std::to_string(i) + ", found 0x" +
                                            hex_prefix({b[i]}));
    while (i < b.size() && b[i] == 0xFF) ++i;  // fill bytes
    if (i >= b.size()) break;
    const uint8_t m = b[i++];
    if (m == 0xD8 || m == 0x01 || (m >= 0xD0 && m <= 0xD7)) continue;  // markers without a length
    if (m == 0xD9 || m == 0xDA)
      throw FieldError(field + ".data", "JPEG has no frame header (SOF) before its scan data");
    if (i + 2 > b.size()) break;
    const std::size_t len = (std::size_t{b[i]} << 8) | b[i + 1];
    if (len < 2) throw FieldError(field + ".data", "JPEG segment at byte " + std::to_string(i) + " has length " + std::to_string(len) + " (< 2)");
    if (m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC) {
      if (len < 7 || i + 7 > b.size()) break;
      const int h = (b[i + 3] << 8) | b[i + 4], w = (b[i + 5] << 8) | b[i + 6];
      return {w, h};
    }
    i += len;
  }
  throw FieldError(field + ".data", "JPEG ends (" + std::to_string(b.size()) + " bytes) before its frame header (SOF)");
}

// Compressed images: the format is checked by magic bytes against the label (only PNG and JPEG
// ever reach OpenCV: its TIFF, JPEG 2000, WebP, GDAL... readers would otherwise take any payload
// labelled PNG) and the size the header declares against the limits and the message's
// width/height BEFORE cv::imdecode allocates anything, so a few-kB file declaring 30000x30000 is
// refused without decoding. OPENCV_IO_MAX_IMAGE_PIXELS (set by insightmapd at start, see
// docs/server.md) is the second wall should a header lie in a way this check misses.
cv::Mat decode_compressed(const wire::Image& image, const std::string& field, int flags, const ImageLimits& limits) {
  const auto& b = image.data();
  if (b.empty()) throw FieldError(field + ".data", "is empty");
  cv::Size declared;
  const char* format = image.encoding() == wire::ENC_PNG ? "PNG" : "JPEG";
  if (image.encoding() == wire::ENC_PNG && is_png(b)) {
    declared = png_header_size(b, field);
  } else if (image.encoding() == wire::ENC_JPEG && is_jpeg(b)) {
    declared = jpeg_header_size(b, field);
  } else {
    const std::string seen = is_png(b) ? " (it is a PNG)" : is_jpeg(b) ? " (it is a JPEG)" : "";
    throw FieldError(field + ".data", std::string("is labelled ") + (image.encoding() == wire::ENC_PNG ? "ENC_PNG" : "ENC_JPEG") +
                                          " but does not start with the " + format + " signature (first bytes " +
                                          hex_prefix(b) + ")" + seen + "; only PNG and JPEG are decoded");
  }
  if (declared.width < 1 || declared.height < 1 || declared.width > limits.max_width ||
      declared.height > limits.max_height)
    throw FieldError(field + ".data", std::string(format) + " header declares " + std::to_string(declared.width) + "x" +
                                          std::to_string(declared.height) + "; valid: 1x1 to " +
                                          std::to_string(limits.max_width) + "x" + std::to_string(limits.max_height));
  const bool width_differs = image.width() && image.width() != static_cast<uint32_t>(declared.width);
  if (width_differs || (image.height() && image.height() != static_cast<uint32_t>(declared.height)))
    throw FieldError(field + (width_differs ? ".width" : ".height"), "says " + std::to_string(image.width()) + "x" + std::to_string(image.height()) +
                                           " but the " + format + " header declares " + std::to_string(declared.width) +
                                           "x" + std::to_string(declared.height));
  const cv::Mat buf(1, static_cast<int>(b.size()), CV_8UC1, const_cast<uint8_t*>(b.data()));
  cv::Mat out;
  try {
    // EXIF orientation is ignored: the pixels are the sensor's, as the intrinsics are, and the
    // decoded size is the size the header declared.
    out = cv::imdecode(buf, flags | cv::IMREAD_IGNORE_ORIENTATION);
  } catch (const cv::Exception& e) {
    throw FieldError(field + ".data", std::string("is not a decodable ") + format + ": " + e.what());
  }
  if (out.empty()) throw FieldError(field + ".data", std::string("is not a decodable ") + format);
  if (out.cols != declared.width || out.rows != declared.height)
    throw FieldError(field + ".data", "decodes to " + std::to_string(out.cols) + "x" + std::to_string(out.rows) +
                                          " but its header declares " + std::to_string(declared.width) + "x" +
                                          std::to_string(declared.height));
  return out;
}

}  // namespace

cv::Mat decode_rgb(const wire::Image& image, const std::string& field, const ImageLimits& limits) {
  switch (image.encoding()) {
    case wire::ENC_RAW_RGB8: {
      check_size(image, field, limits);
      check_raw_bytes(image, field, 3);
      cv::Mat out(static_cast<int>(image.height()), static_cast<int>(image.width()), CV_8UC3);
      std::memcpy(out.data, image.data().data(), image.data().size());
      return out;
    }
    case wire::ENC_JPEG:
    case wire::ENC_PNG: {
      cv::Mat bgr = decode_compressed(image, field, cv::IMREAD_COLOR, limits);
      cv::Mat rgb;
      cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
      return rgb;
    }
    default:
      throw FieldError(field + ".encoding", "encoding " + std::to_string(image.encoding()) +
                                                " is not an RGB encoding; valid: ENC_JPEG, ENC_PNG, ENC_RAW_RGB8");
  }
}

cv::Mat decode_depth(const wire::Image& image, const std::string& field, const ImageLimits& limits) {
  cv::Mat depth;
  switch (image.encoding()) {
    case wire::ENC_RAW_DEPTH_F32: {
      check_size(image, field, limits);
      check_raw_bytes(image, field, 4);
      depth.create(static_cast<int>(image.height()), static_cast<int>(image.width()), CV_32FC1);
      std::memcpy(depth.data, image.data().data(), image.data().size());
      for (int v = 0; v < depth.rows; ++v)
        for (int u = 0; u < depth.cols; ++u) {
          const float z = depth.at<float>(v, u);
          if (!std::isfinite(z) || z < 0.0f)
            throw FieldError(field + ".data", "depth at pixel (" + std::to_string(u) + ", " + std::to_string(v) +
                                                  ") is " + std::to_string(z) +
                                                  "; use 0 for no measurement, never NaN/Inf/negative");
        }
      return depth;
    }
    case wire::ENC_RAW_DEPTH_U16MM:
    case wire::ENC_PNG: {
      cv::Mat mm;
      if (image.encoding() == wire::ENC_RAW_DEPTH_U16MM) {
        check_size(image, field, limits);
        check_raw_bytes(image, field, 2);
        mm.create(static_cast<int>(image.height()), static_cast<int>(image.width()), CV_16UC1);
        std::memcpy(mm.data, image.data().data(), image.data().size());
      } else {
        mm = decode_compressed(image, field, cv::IMREAD_UNCHANGED, limits);
        if (mm.type() != CV_16UC1)
          throw FieldError(field + ".data", "depth PNG must be 16-bit single-channel millimetres");
      }
      mm.convertTo(depth, CV_32FC1, 1e-3);
      return depth;
    }
    default:
      throw FieldError(field + ".encoding",
                       "encoding " + std::to_string(image.encoding()) +
                           " is not a depth encoding; valid: ENC_PNG (16-bit mm), ENC_RAW_DEPTH_U16MM, ENC_RAW_DEPTH_F32");
  }
}

wire::Image encode_rgb(const cv::Mat& rgb, wire::ImageEncoding encoding) {
  if (rgb.type() != CV_8UC3) throw std::invalid_argument("encode_rgb needs CV_8UC3 RGB");
  wire::Image out;
  out.encoding(encoding);
  out.width(static_cast<uint32_t>(rgb.cols));
  out.height(static_cast<uint32_t>(rgb.rows));
  if (encoding == wire::ENC_RAW_RGB8) {
    cv::Mat c = rgb.isContinuous() ? rgb : rgb.clone();
    out.data().assign(c.data, c.data + c.total() * 3);
    return out;
  }
  if (encoding != wire::ENC_JPEG && encoding != wire::ENC_PNG)
    throw std::invalid_argument("encode_rgb: encoding " + std::to_string(encoding) + " is not an RGB encoding");
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<uint8_t> buf;
  if (!cv::imencode(encoding == wire::ENC_JPEG ? ".jpg" : ".png", bgr, buf))
    throw std::runtime_error("encode_rgb: OpenCV could not encode");
  out.data() = std::move(buf);
  return out;
}

wire::Image encode_depth(const cv::Mat& depth_m, wire::ImageEncoding encoding) {
  if (depth_m.type() != CV_32FC1) throw std::invalid_argument("encode_depth needs CV_32FC1 metres");
  wire::Image out;
  out.encoding(encoding);
  out.width(static_cast<uint32_t>(depth_m.cols));
  out.height(static_cast<uint32_t>(depth_m.rows));
  if (encoding == wire::ENC_RAW_DEPTH_F32) {
    cv::Mat c = depth_m.isContinuous() ? depth_m : depth_m.clone();
    const auto* p = reinterpret_cast<const uint8_t*>(c.data);
    out.data().assign(p, p + c.total() * 4);
    return out;
  }
  cv::Mat clean = depth_m.clone();
  clean.setTo(0.0f, clean != clean);  // NaN -> 0 (no measurement) before the integer cast
  cv::Mat mm;
  clean.convertTo(mm, CV_16UC1, 1000.0);
  if (encoding == wire::ENC_RAW_DEPTH_U16MM) {
    const auto* p = reinterpret_cast<const uint8_t*>(mm.data);
    out.data().assign(p, p + mm.total() * 2);
    return out;
  }
  if (encoding != wire::ENC_PNG)
    throw std::invalid_argument("encode_depth: encoding " + std::to_string(encoding) + " is not a depth encoding");
  std::vector<uint8_t> buf;
  if (!cv::imencode(".png", mm, buf)) throw std::runtime_error("encode_depth: OpenCV could not encode");
  out.data() = std::move(buf);
  return out;
}

Eigen::Isometry3f pose_from_wire(const wire::Pose& pose, const std::string& field) {
  const auto& p = pose.position();
  const auto& q = pose.orientation();
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(p[i])) throw FieldError(field + ".position", "component " + std::to_string(i) + " is not finite");
  double n2 = 0.0;
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(q[i]))
      throw FieldError(field + ".orientation", "component " + std::to_string(i) + " is not finite");
    n2 += q[i] * q[i];
  }
  const double norm = std::sqrt(n2);
  if (std::abs(norm - 1.0) > 1e-3)
    throw FieldError(field + ".orientation",
                     "quaternion norm is " + std::to_string(norm) + "; it must be a unit quaternion (w, x, y, z)");
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() = Eigen::Quaternionf(static_cast<float>(q[0] / norm), static_cast<float>(q[1] / norm),
                                  static_cast<float>(q[2] / norm), static_cast<float>(q[3] / norm))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3f(static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2]));
  return T;
}

wire::Pose pose_to_wire(const Eigen::Isometry3f& T_world_cam) {
  wire::Pose out;
  const Eigen::Quaternionf q(T_world_cam.rotation());
  out.position({T_world_cam.translation().x(), T_world_cam.translation().y(), T_world_cam.translation().z()});
  out.orientation({q.w(), q.x(), q.y(), q.z()});
  return out;
}

void register_wire_type_objects() {
  static std::once_flag once;
  std::call_once(once, [] { registerinsightmapTypes(); });
}

std::string reply_filter_parameter(const std::string& client_id) {
  if (client_id.empty() || client_id.size() > 128)
    throw std::invalid_argument("client id must be 1-128 bytes (got " + std::to_string(client_id.size()) + ")");
  for (char c : client_id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' || c == ':' || c == '-'))
      throw std::invalid_argument("client id '" + client_id + "' holds '" + std::string(1, c) +
                                  "'; allowed: letters, digits, _ . : -");
  return "'" + client_id + "'";
}

std::string to_string(wire::ErrorCode code) {
  switch (code) {
    case wire::OK: return "OK";
    case wire::INVALID_ARGUMENT: return "INVALID_ARGUMENT";
    case wire::NOT_FOUND: return "NOT_FOUND";
    case wire::REJECTED: return "REJECTED";
    case wire::EXPIRED: return "EXPIRED";
    case wire::SUPERSEDED: return "SUPERSEDED";
    case wire::CANCELLED: return "CANCELLED";
    case wire::INTERNAL: return "INTERNAL";
  }
  return "UNKNOWN(" + std::to_string(static_cast<int>(code)) + ")";
}

std::string to_string(wire::RequestKind kind) {
  static const char* names[] = {"handshake", "status", "open_session", "observe", "act", "observe_act", "close_session",
                                "upload_scene", "qa", "ground", "imagine", "cancel", "reload"};
  const auto i = static_cast<size_t>(kind);
  return i < std::size(names) ? names[i] : "unknown(" + std::to_string(i) + ")";
}

}  // namespace insightmap::protocol
