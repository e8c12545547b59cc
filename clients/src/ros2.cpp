#include "insightmap/clients/ros2.hpp"

#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>

namespace insightmap::clients::ros2 {

namespace {

bool host_is_big_endian() {
  const std::uint16_t one = 1;
  unsigned char first = 0;
  std::memcpy(&first, &one, 1);
  return first == 0;
}

std::string size_text(std::uint32_t w, std::uint32_t h) { return std::to_string(w) + "x" + std::to_string(h); }

// Checks the geometry every image shares and returns the row stride.
std::size_t checked_step(const sensor_msgs::msg::Image& image, const char* what, std::size_t bytes_per_pixel) {
  if (image.width() == 0 || image.height() == 0)
    throw InputError(std::string(what) + " image: size " + size_text(image.width(), image.height()) +
                     " (width and height must be > 0)");
  if (image.width() > 8192 || image.height() > 8192)
    throw InputError(std::string(what) + " image: size " + size_text(image.width(), image.height()) +
                     " exceeds 8192x8192");
  const std::size_t row = static_cast<std::size_t>(image.width()) * bytes_per_pixel;
  if (image.step() < row)
    throw InputError(std::string(what) + " image: step " + std::to_string(image.step()) + " < width " +
                     std::to_string(image.width()) + " * " + std::to_string(bytes_per_pixel) + " bytes of '" +
                     image.encoding() + "'");
  const std::size_t need = static_cast<std::size_t>(image.step()) * image.height();
  if (image.data().size() < need)
    throw InputError(std::string(what) + " image: data holds " + std::to_string(image.data().size()) +
                     " bytes, step " + std::to_string(image.step()) + " * height " + std::to_string(image.height()) +
                     " = " + std::to_string(need) + " needed");
  return image.step();
}

bool valid_name_char(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '/';
}

}  // namespace

std::string dds_topic(const std::string& ns, const std::string& name) {
  if (name.empty()) throw std::invalid_argument("topic name is empty");
  for (const std::string* s : {&ns, &name})
    for (char c : *s)
      if (!valid_name_char(c))
        throw std::invalid_argument("topic name '" + *s + "': character '" + std::string(1, c) +
                                    "' is not allowed (ROS names use [A-Za-z0-9_/])");
  std::string full = name.front() == '/' ? name : ns + "/" + name;
  // Collapse repeated '/' ("/robot1/" + "/x") and drop a trailing one: ROS names have neither.
  std::string out;
  for (char c : full)
    if (!(c == '/' && !out.empty() && out.back() == '/')) out += c;
  if (out.empty() || out.front() != '/') out.insert(out.begin(), '/');
  while (out.size() > 1 && out.back() == '/') out.pop_back();
  if (out == "/") throw std::invalid_argument("topic name '" + name + "' under namespace '" + ns + "' is empty");
  return "rt" + out;
}

std::int64_t stamp_ns(const builtin_interfaces::msg::Time& t) {
  return static_cast<std::int64_t>(t.sec()) * 1000000000LL + static_cast<std::int64_t>(t.nanosec());
}

builtin_interfaces::msg::Time stamp_from_ns(std::int64_t ns) {
  builtin_interfaces::msg::Time t;
  std::int64_t sec = ns / 1000000000LL, rem = ns % 1000000000LL;
  if (rem < 0) rem += 1000000000LL, sec -= 1;
  t.sec(static_cast<std::int32_t>(sec));
  t.nanosec(static_cast<std::uint32_t>(rem));
  return t;
}

cv::Mat colour_from_image(const sensor_msgs::msg::Image& image) {
  const std::string& enc = image.encoding();
  if (enc != "rgb8" && enc != "bgr8")
    throw InputError("colour image: unknown encoding '" + enc + "'; known: rgb8, bgr8");
  const std::size_t step = checked_step(image, "colour", 3);
  const int w = static_cast<int>(image.width()), h = static_cast<int>(image.height());
  cv::Mat out(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    const std::uint8_t* src = image.data().data() + static_cast<std::size_t>(y) * step;
    auto* dst = out.ptr<std::uint8_t>(y);
    if (enc == "rgb8") {
      std::memcpy(dst, src, static_cast<std::size_t>(w) * 3);
    } else {
      for (int x = 0; x < w; ++x) dst[3 * x] = src[3 * x + 2], dst[3 * x + 1] = src[3 * x + 1], dst[3 * x + 2] = src[3 * x];
    }
  }
  return out;
}

cv::Mat depth_from_image(const sensor_msgs::msg::Image& image) {
  const std::string& enc = image.encoding();
  const bool u16 = enc == "16UC1";
  if (!u16 && enc != "32FC1") throw InputError("depth image: unknown encoding '" + enc + "'; known: 16UC1 (mm), 32FC1 (m)");
  if (image.is_bigendian() > 1)
    throw InputError("depth image: is_bigendian " + std::to_string(image.is_bigendian()) + " (must be 0 or 1)");
  const std::size_t step = checked_step(image, "depth", u16 ? 2 : 4);
  const bool swap = (image.is_bigendian() == 1) != host_is_big_endian();
  const int w = static_cast<int>(image.width()), h = static_cast<int>(image.height());
  cv::Mat out(h, w, CV_32FC1);
  for (int y = 0; y < h; ++y) {
    const std::uint8_t* src = image.data().data() + static_cast<std::size_t>(y) * step;
    auto* dst = out.ptr<float>(y);
    for (int x = 0; x < w; ++x) {
      if (u16) {
        std::uint8_t b[2] = {src[2 * x], src[2 * x + 1]};
        if (swap) std::swap(b[0], b[1]);
        std::uint16_t mm = 0;
        std::memcpy(&mm, b, 2);
        dst[x] = static_cast<float>(mm) * 0.001f;
      } else {
        std::uint8_t b[4] = {src[4 * x], src[4 * x + 1], src[4 * x + 2], src[4 * x + 3]};
        if (swap) std::swap(b[0], b[3]), std::swap(b[1], b[2]);
        float m = 0;
        std::memcpy(&m, b, 4);
        // REP-118: NaN = no return, -Inf too close, +Inf too far. All are "no measurement" here.
        dst[x] = std::isfinite(m) && m > 0.0f ? m : 0.0f;
      }
    }
  }
  return out;
}

sensor_msgs::msg::Image image_from_rgb(const cv::Mat& rgb, const builtin_interfaces::msg::Time& stamp,
                                       const std::string& frame_id) {
  if (rgb.type() != CV_8UC3) throw std::invalid_argument("image_from_rgb: expects CV_8UC3");
  sensor_msgs::msg::Image m;
  m.header().stamp(stamp);
  m.header().frame_id(frame_id);
  m.width(static_cast<std::uint32_t>(rgb.cols));
  m.height(static_cast<std::uint32_t>(rgb.rows));
  m.encoding("rgb8");
  m.is_bigendian(0);
  m.step(static_cast<std::uint32_t>(rgb.cols * 3));
  m.data().resize(static_cast<std::size_t>(rgb.cols) * 3 * static_cast<std::size_t>(rgb.rows));
  for (int y = 0; y < rgb.rows; ++y)
    std::memcpy(m.data().data() + static_cast<std::size_t>(y) * m.step(), rgb.ptr<std::uint8_t>(y),
                static_cast<std::size_t>(rgb.cols) * 3);
  return m;
}

wire::CameraIntrinsics intrinsics_from_camera_info(const sensor_msgs::msg::CameraInfo& info) {
  if (info.width() == 0 || info.height() == 0)
    throw InputError("camera info: size " + size_text(info.width(), info.height()) + " (width and height must be > 0)");
  if (info.binning_x() > 1 || info.binning_y() > 1)
    throw InputError("camera info: binning " + std::to_string(info.binning_x()) + "x" + std::to_string(info.binning_y()) +
                     " is not supported (publish full-resolution intrinsics)");
  if (info.roi().width() != 0 || info.roi().height() != 0)
    throw InputError("camera info: region of interest " + size_text(info.roi().width(), info.roi().height()) +
                     " is not supported (roi must be all zeros)");
  const auto& k = info.k();
  const double fx = k[0], fy = k[4], cx = k[2], cy = k[5];
  if (!(std::isfinite(fx) && std::isfinite(fy) && fx > 0 && fy > 0))
    throw InputError("camera info: focal lengths k[0] = " + std::to_string(fx) + ", k[4] = " + std::to_string(fy) +
                     " (must be finite and > 0)");
  if (!(std::isfinite(cx) && std::isfinite(cy)))
    throw InputError("camera info: principal point k[2], k[5] is not finite");
  wire::CameraIntrinsics out;
  out.width(info.width());
  out.height(info.height());
  out.fx(static_cast<float>(fx));
  out.fy(static_cast<float>(fy));
  out.cx(static_cast<float>(cx));
  out.cy(static_cast<float>(cy));
  return out;
}

Eigen::Isometry3d T_base_cam(const CameraMount& mount) {
  // ROS <camera>_link (x forward, y left, z up) -> <camera>_optical_frame (x right, y down,
  // z forward): columns are the optical axes in link coordinates.
  Eigen::Matrix3d R_link_optical;
  R_link_optical << 0, 0, 1,  //
      -1, 0, 0,               //
      0, -1, 0;
  const Eigen::Matrix3d R_base_link = (Eigen::AngleAxisd(mount.rpy.z(), Eigen::Vector3d::UnitZ()) *
                                       Eigen::AngleAxisd(mount.rpy.y(), Eigen::Vector3d::UnitY()) *
                                       Eigen::AngleAxisd(mount.rpy.x(), Eigen::Vector3d::UnitX()))
                                          .toRotationMatrix();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R_base_link * R_link_optical;
  T.translation() = mount.xyz;
  return T;
}

Eigen::Isometry3d pose_from_ros(const geometry_msgs::msg::Pose& pose) {
  const auto& p = pose.position();
  const auto& q = pose.orientation();
  if (!(std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z())))
    throw InputError("pose: position is not finite");
  const double n = std::sqrt(q.x() * q.x() + q.y() * q.y() + q.z() * q.z() + q.w() * q.w());
  if (!std::isfinite(n) || std::abs(n - 1.0) > 1e-3) {
    std::ostringstream s;
    s << "pose: orientation (x " << q.x() << ", y " << q.y() << ", z " << q.z() << ", w " << q.w() << ") has norm " << n
      << " (must be a unit quaternion within 1e-3)";
    throw InputError(s.str());
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(q.w() / n, q.x() / n, q.y() / n, q.z() / n).toRotationMatrix();
  T.translation() = Eigen::Vector3d(p.x(), p.y(), p.z());
  return T;
}

geometry_msgs::msg::Pose pose_to_ros(const Eigen::Isometry3d& T) {
  geometry_msgs::msg::Pose out;
  out.position().x(T.translation().x());
  out.position().y(T.translation().y());
  out.position().z(T.translation().z());
  const Eigen::Quaterniond q(T.linear());
  out.orientation().x(q.x());
  out.orientation().y(q.y());
  out.orientation().z(q.z());
  out.orientation().w(q.w());
  return out;
}

Eigen::Isometry3f T_world_cam(const Eigen::Isometry3d& T_world_base, const CameraMount& mount) {
  const Eigen::Isometry3d T = T_world_base * T_base_cam(mount);
  return T.cast<float>();
}

geometry_msgs::msg::Twist twist_for_action(wire::ActionType action, double speed_mps, double turn_rate_rps) {
  geometry_msgs::msg::Twist t;  // every component 0
  switch (action) {
    case wire::ACT_FORWARD: t.linear().x(speed_mps); break;
    case wire::ACT_TURN_LEFT: t.angular().z(turn_rate_rps); break;
    case wire::ACT_TURN_RIGHT: t.angular().z(-turn_rate_rps); break;
    default: break;
  }
  return t;
}

}  // namespace insightmap::clients::ros2
