// Wire <-> native conversions: every encoding round-trips, every malformed input is refused with
// the offending field named, and the QoS sets resolve to profiles that exist in their XML files.
#include "insightmap/protocol/dds.hpp"
#include "insightmap/protocol/wire.hpp"

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <fastrtps/types/TypeObjectFactory.h>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <cstdint>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <string>
#include <thread>
#include <vector>

using namespace insightmap;
namespace fdds = eprosima::fastdds::dds;

namespace {
cv::Mat test_rgb() {
  cv::Mat m(12, 16, CV_8UC3);
  for (int v = 0; v < m.rows; ++v)
    for (int u = 0; u < m.cols; ++u) m.at<cv::Vec3b>(v, u) = cv::Vec3b(u * 10, v * 20, 7);
  return m;
}
cv::Mat test_depth() {
  cv::Mat d(12, 16, CV_32FC1);
  for (int v = 0; v < d.rows; ++v)
    for (int u = 0; u < d.cols; ++u) d.at<float>(v, u) = 0.5f + 0.125f * static_cast<float>(u);
  return d;
}
std::string field_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const protocol::FieldError& e) {
    return e.field;
  }
  return "<no error>";
}
std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "<no error>";
}

// CRC-32 of PNG chunks (ISO 3309, the polynomial libpng checks), so a forged header is a valid PNG
// header and only its declared size is hostile.
std::uint32_t crc32(const std::uint8_t* p, std::size_t n) {
  std::uint32_t c = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return c ^ 0xFFFFFFFFu;
}
void put_be32(std::vector<std::uint8_t>& b, std::size_t at, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) b[at + static_cast<std::size_t>(k)] = static_cast<std::uint8_t>(v >> (24 - 8 * k));
}
// A real PNG of a small image whose IHDR is rewritten to declare width x height (CRC fixed): the
// few-kB decompression bomb of issue 18.
wire::Image png_declaring(std::uint32_t width, std::uint32_t height) {
  auto img = protocol::encode_rgb(test_rgb(), wire::ENC_PNG);
  auto& b = img.data();
  put_be32(b, 16, width);
  put_be32(b, 20, height);
  put_be32(b, 29, crc32(b.data() + 12, 17));  // CRC over "IHDR" + its 13 data bytes
  img.width(0);
  img.height(0);
  return img;
}
// A real JPEG whose first frame header (SOFn) is rewritten to declare width x height.
wire::Image jpeg_declaring(std::uint16_t width, std::uint16_t height) {
  auto img = protocol::encode_rgb(test_rgb(), wire::ENC_JPEG);
  auto& b = img.data();
  for (std::size_t i = 2; i + 9 < b.size();) {
    const std::uint8_t m = b[i + 1];
    const std::size_t len = (static_cast<std::size_t>(b[i + 2]) << 8) | b[i + 3];
    if (m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC) {
      b[i + 5] = static_cast<std::uint8_t>(height >> 8);
      b[i + 6] = static_cast<std::uint8_t>(height);
      b[i + 7] = static_cast<std::uint8_t>(width >> 8);
      b[i + 8] = static_cast<std::uint8_t>(width);
      break;
    }
    i += 2 + len;
  }
  img.width(0);
  img.height(0);
  return img;
}
}  // namespace

TEST(Wire, RgbRoundTripsThroughLosslessEncodings) {
  const cv::Mat rgb = test_rgb();
  for (auto enc : {wire::ENC_PNG, wire::ENC_RAW_RGB8}) {
    const cv::Mat back = protocol::decode_rgb(protocol::encode_rgb(rgb, enc), "rgb");
    EXPECT_EQ(cv::norm(back, rgb, cv::NORM_INF), 0.0) << enc;
  }
  const cv::Mat jpeg = protocol::decode_rgb(protocol::encode_rgb(rgb, wire::ENC_JPEG), "rgb");
  EXPECT_EQ(jpeg.size(), rgb.size());
}

TEST(Wire, DepthRoundTripsInMetres) {
  const cv::Mat d = test_depth();
  EXPECT_EQ(cv::norm(protocol::decode_depth(protocol::encode_depth(d, wire::ENC_RAW_DEPTH_F32), "d"), d, cv::NORM_INF), 0.0);
  // 16-bit millimetres: exact to 1 mm.
  for (auto enc : {wire::ENC_PNG, wire::ENC_RAW_DEPTH_U16MM})
    EXPECT_LE(cv::norm(protocol::decode_depth(protocol::encode_depth(d, enc), "d"), d, cv::NORM_INF), 0.0011) << enc;
}

TEST(Wire, MalformedImagesNameTheField) {
  auto img = protocol::encode_rgb(test_rgb(), wire::ENC_RAW_RGB8);
  img.data().pop_back();
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(img, "observe.frame.rgb"); }), "observe.frame.rgb.data");
  img = protocol::encode_rgb(test_rgb(), wire::ENC_RAW_RGB8);
  img.width(0);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(img, "f.rgb"); }), "f.rgb.width");
  auto big = protocol::encode_rgb(test_rgb(), wire::ENC_RAW_RGB8);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(big, "f.rgb", {8, 8}); }), "f.rgb.width");
  auto png = protocol::encode_rgb(test_rgb(), wire::ENC_PNG);
  png.width(99);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(png, "f.rgb"); }), "f.rgb.width");
  // A bad height is named .height (issue 18: it was named .width).
  img = protocol::encode_rgb(test_rgb(), wire::ENC_RAW_RGB8);
  img.height(0);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(img, "f.rgb"); }), "f.rgb.height");
  const cv::Mat tall(12, 4, CV_8UC3, cv::Scalar(1, 2, 3));
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(protocol::encode_rgb(tall, wire::ENC_RAW_RGB8), "f.rgb", {8, 8}); }),
            "f.rgb.height");
  auto png_h = protocol::encode_rgb(test_rgb(), wire::ENC_PNG);
  png_h.height(99);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(png_h, "f.rgb"); }), "f.rgb.height");
  png.data().resize(10);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(png, "f.rgb"); }), "f.rgb.data");
  auto depth_as_rgb = protocol::encode_depth(test_depth(), wire::ENC_RAW_DEPTH_F32);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(depth_as_rgb, "f.rgb"); }), "f.rgb.encoding");
  cv::Mat d = test_depth();
  d.at<float>(3, 4) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(field_of([&] { protocol::decode_depth(protocol::encode_depth(d, wire::ENC_RAW_DEPTH_F32), "f.depth"); }),
            "f.depth.data");
  d.at<float>(3, 4) = -1.0f;
  EXPECT_EQ(field_of([&] { protocol::decode_depth(protocol::encode_depth(d, wire::ENC_RAW_DEPTH_F32), "f.depth"); }),
            "f.depth.data");
  // An 8-bit PNG is not a depth image.
  auto rgb_png = protocol::encode_rgb(test_rgb(), wire::ENC_PNG);
  EXPECT_EQ(field_of([&] { protocol::decode_depth(rgb_png, "f.depth"); }), "f.depth.data");
}

// Issue 18: the header's declared size is checked before any pixel buffer exists, so a few-kB PNG
// or JPEG declaring 30000x30000 is refused without decoding; and only PNG and JPEG reach OpenCV,
// whatever the label says (its TIFF, JPEG 2000, WebP... decoders are not attack surface).
TEST(Wire, ImageHeadersAreCheckedBeforeDecoding) {
  // The forged headers are otherwise intact: under the limit they decode as far as the data goes.
  EXPECT_EQ(protocol::decode_rgb(png_declaring(16, 12), "f.rgb").size(), cv::Size(16, 12));
  EXPECT_EQ(protocol::decode_rgb(jpeg_declaring(16, 12), "f.rgb").size(), cv::Size(16, 12));

  const auto png_bomb = png_declaring(30000, 30000);
  EXPECT_LT(png_bomb.data().size(), 4096u);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(png_bomb, "f.rgb"); }), "f.rgb.data");
  const auto pm = message_of([&] { protocol::decode_rgb(png_bomb, "f.rgb"); });
  EXPECT_NE(pm.find("PNG header declares 30000x30000"), std::string::npos) << pm;
  EXPECT_NE(pm.find("1024x1024"), std::string::npos) << pm;
  EXPECT_EQ(field_of([&] { protocol::decode_depth(png_bomb, "f.depth"); }), "f.depth.data");

  const auto jpeg_bomb = jpeg_declaring(30000, 30000);
  const auto jm = message_of([&] { protocol::decode_rgb(jpeg_bomb, "f.rgb"); });
  EXPECT_NE(jm.find("JPEG header declares 30000x30000"), std::string::npos) << jm;
  // Within the limit but not the size the message says: refused before decoding too.
  auto wrong = png_declaring(600, 400);
  wrong.width(16);
  wrong.height(12);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(wrong, "f.rgb"); }), "f.rgb.width");
  EXPECT_NE(message_of([&] { protocol::decode_rgb(wrong, "f.rgb"); }).find("600x400"), std::string::npos);
  // A zero dimension in the header.
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(png_declaring(0, 12), "f.rgb"); }), "f.rgb.data");

  // Magic bytes: a TIFF (or a JPEG) labelled PNG, a PNG labelled JPEG, garbage, a truncated header.
  const cv::Mat bgr = test_rgb();
  std::vector<std::uint8_t> tiff;
  ASSERT_TRUE(cv::imencode(".tiff", bgr, tiff));
  wire::Image as_png;
  as_png.encoding(wire::ENC_PNG);
  as_png.data(tiff);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(as_png, "f.rgb"); }), "f.rgb.data");
  const auto tm = message_of([&] { protocol::decode_rgb(as_png, "f.rgb"); });
  EXPECT_NE(tm.find("labelled ENC_PNG"), std::string::npos) << tm;
  EXPECT_EQ(field_of([&] { protocol::decode_depth(as_png, "f.depth"); }), "f.depth.data");
  auto png_as_jpeg = protocol::encode_rgb(test_rgb(), wire::ENC_PNG);
  png_as_jpeg.encoding(wire::ENC_JPEG);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(png_as_jpeg, "f.rgb"); }), "f.rgb.data");
  auto jpeg_as_png = protocol::encode_rgb(test_rgb(), wire::ENC_JPEG);
  jpeg_as_png.encoding(wire::ENC_PNG);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(jpeg_as_png, "f.rgb"); }), "f.rgb.data");
  auto short_png = protocol::encode_rgb(test_rgb(), wire::ENC_PNG);
  short_png.data().resize(20);
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(short_png, "f.rgb"); }), "f.rgb.data");
  auto sos_first = protocol::encode_rgb(test_rgb(), wire::ENC_JPEG);
  sos_first.data() = {0xFF, 0xD8, 0xFF, 0xDA, 0x00, 0x08, 1, 2, 3, 4, 5, 6, 0xFF, 0xD9};
  EXPECT_EQ(field_of([&] { protocol::decode_rgb(sos_first, "f.rgb"); }), "f.rgb.data");
}

TEST(Wire, PoseRoundTripsAndRejectsNonUnitQuaternions) {
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() = Eigen::AngleAxisf(0.7f, Eigen::Vector3f(0.2f, 0.3f, 0.9f).normalized()).toRotationMatrix();
  T.translation() = Eigen::Vector3f(1.0f, -2.0f, 0.5f);
  const auto back = protocol::pose_from_wire(protocol::pose_to_wire(T), "pose");
  EXPECT_LT((back.matrix() - T.matrix()).norm(), 1e-5f);
  auto p = protocol::pose_to_wire(T);
  p.orientation({1.0, 0.5, 0.0, 0.0});
  EXPECT_EQ(field_of([&] { protocol::pose_from_wire(p, "f.T_world_cam"); }), "f.T_world_cam.orientation");
  p = protocol::pose_to_wire(T);
  p.position({0.0, std::nan(""), 0.0});
  EXPECT_EQ(field_of([&] { protocol::pose_from_wire(p, "f.T_world_cam"); }), "f.T_world_cam.position");
}

TEST(Wire, QosSetsNameProfilesThatExist) {
  EXPECT_THROW(protocol::qos_set("carrier-pigeon"), std::invalid_argument);
  for (const char* name : {"localhost", "robot_wifi"}) {
    const auto q = protocol::qos_set(name);
    protocol::load_profiles(q.xml_path);
    fdds::DomainParticipantQos pqos;
    EXPECT_EQ(fdds::DomainParticipantFactory::get_instance()->get_participant_qos_from_profile(q.participant, pqos),
              eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK)
        << name;
  }
  const auto wifi = protocol::qos_set("robot_wifi");
  EXPECT_NE(wifi.frames_reader, wifi.request_reader) << "frames are best-effort on Wi-Fi";
}

TEST(Wire, ReplyFilterParameterQuotesAndValidatesClientIds) {
  EXPECT_EQ(protocol::reply_filter_parameter("robot-7.a:b_c"), "'robot-7.a:b_c'");
  EXPECT_THROW(protocol::reply_filter_parameter(""), std::invalid_argument);
  EXPECT_THROW(protocol::reply_filter_parameter("x' OR '1'='1"), std::invalid_argument);
}

// fastddsgen 2.x calls registerinsightmapTypes() from every generated constructor; the build wraps it
// (protocol/register_types_once.cmake) so the TypeObjects are added once per process instead of once
// per constructed message (about 0.8 ms each before). The registration must still happen, from any
// thread, before the first message is used: the reply content filter reads field names from it.
TEST(WireTypes, TypeObjectsAreRegisteredOncePerProcess) {
  std::ifstream in(INSIGHTMAP_TYPEOBJECT_CXX);
  ASSERT_TRUE(in) << INSIGHTMAP_TYPEOBJECT_CXX;
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("std::call_once(once, registerinsightmapTypes_all);"), std::string::npos)
      << "the generated TypeObject source lost its once-per-process wrapper";
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([] {
      for (int i = 0; i < 100; ++i) {
        wire::Reply r;
        r.seq(static_cast<std::uint64_t>(i));
      }
    });
  for (auto& t : threads) t.join();
  auto* factory = eprosima::fastrtps::types::TypeObjectFactory::get_instance();
  EXPECT_NE(factory->get_type_object("insightmap::wire::Reply", true), nullptr);
  EXPECT_NE(factory->get_type_object("insightmap::wire::Request", true), nullptr);
}
