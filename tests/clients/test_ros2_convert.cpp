// ROS 2 message conversions of the bridge (clients/ros2.hpp): topic names, images, intrinsics,
// frames; bad input is an InputError naming the value.
#include "insightmap/clients/ros2.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

namespace r2 = insightmap::clients::ros2;

namespace {

sensor_msgs::msg::Image image(std::uint32_t w, std::uint32_t h, const std::string& enc, std::uint32_t step) {
  sensor_msgs::msg::Image m;
  m.width(w), m.height(h), m.encoding(enc), m.step(step);
  m.data().assign(static_cast<std::size_t>(step) * h, 0);
  return m;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const r2::InputError& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

TEST(Ros2Convert, TopicNamesFollowTheRmwConvention) {
  EXPECT_EQ(r2::dds_topic("/robot1", "camera/color/image_raw"), "rt/robot1/camera/color/image_raw");
  EXPECT_EQ(r2::dds_topic("/robot1/", "odom"), "rt/robot1/odom");
  EXPECT_EQ(r2::dds_topic("", "odom"), "rt/odom");
  EXPECT_EQ(r2::dds_topic("/", "odom"), "rt/odom");
  EXPECT_EQ(r2::dds_topic("robot1", "odom"), "rt/robot1/odom");
  EXPECT_EQ(r2::dds_topic("/robot1", "/tf"), "rt/tf");  // absolute names ignore the namespace
  EXPECT_THROW(r2::dds_topic("/robot 1", "odom"), std::invalid_argument);
  EXPECT_THROW(r2::dds_topic("/robot1", "~/odom"), std::invalid_argument);
  EXPECT_THROW(r2::dds_topic("/robot1", ""), std::invalid_argument);
}

TEST(Ros2Convert, ColourRgb8AndBgr8WithRowPadding) {
  auto m = image(2, 1, "bgr8", 8);  // 2 bytes of padding per row
  const std::uint8_t px[6] = {1, 2, 3, 4, 5, 6};
  std::memcpy(m.data().data(), px, 6);
  cv::Mat rgb = r2::colour_from_image(m);
  ASSERT_EQ(rgb.type(), CV_8UC3);
  EXPECT_EQ(rgb.at<cv::Vec3b>(0, 0), cv::Vec3b(3, 2, 1));
  EXPECT_EQ(rgb.at<cv::Vec3b>(0, 1), cv::Vec3b(6, 5, 4));
  m.encoding("rgb8");
  rgb = r2::colour_from_image(m);
  EXPECT_EQ(rgb.at<cv::Vec3b>(0, 1), cv::Vec3b(4, 5, 6));
  // And back: rgb8 with a dense step.
  const auto out = r2::image_from_rgb(rgb, r2::stamp_from_ns(5), "cam");
  EXPECT_EQ(out.encoding(), "rgb8");
  EXPECT_EQ(out.step(), 6u);
  EXPECT_EQ(out.data()[3], 4);
}

TEST(Ros2Convert, BadImagesNameTheValue) {
  EXPECT_EQ(error_of([] { r2::colour_from_image(image(4, 2, "mono8", 4)); }),
            "colour image: unknown encoding 'mono8'; known: rgb8, bgr8");
  EXPECT_EQ(error_of([] { r2::colour_from_image(image(4, 2, "rgb8", 11)); }),
            "colour image: step 11 < width 4 * 3 bytes of 'rgb8'");
  auto short_data = image(4, 2, "rgb8", 12);
  short_data.data().resize(20);
  EXPECT_EQ(error_of([&] { r2::colour_from_image(short_data); }),
            "colour image: data holds 20 bytes, step 12 * height 2 = 24 needed");
  EXPECT_EQ(error_of([] { r2::depth_from_image(image(4, 2, "16UC3", 24)); }),
            "depth image: unknown encoding '16UC3'; known: 16UC1 (mm), 32FC1 (m)");
  EXPECT_EQ(error_of([] { r2::depth_from_image(image(0, 2, "32FC1", 0)); }),
            "depth image: size 0x2 (width and height must be > 0)");
}

TEST(Ros2Convert, Depth16UC1MillimetresAnd32FC1MetresEitherEndianness) {
  auto mm = image(2, 1, "16UC1", 4);
  const std::uint16_t v[2] = {1500, 0};
  std::memcpy(mm.data().data(), v, 4);  // host order = little endian on every target we build
  cv::Mat d = r2::depth_from_image(mm);
  EXPECT_FLOAT_EQ(d.at<float>(0, 0), 1.5f);
  EXPECT_EQ(d.at<float>(0, 1), 0.0f);
  mm.is_bigendian(1);
  std::swap(mm.data()[0], mm.data()[1]);
  EXPECT_FLOAT_EQ(r2::depth_from_image(mm).at<float>(0, 0), 1.5f);

  auto m = image(4, 1, "32FC1", 16);
  const float f[4] = {2.25f, std::nanf(""), -INFINITY, -1.0f};
  std::memcpy(m.data().data(), f, 16);
  d = r2::depth_from_image(m);
  EXPECT_EQ(d.at<float>(0, 0), 2.25f);
  for (int x = 1; x < 4; ++x) EXPECT_EQ(d.at<float>(0, x), 0.0f) << x;  // REP-118 invalid -> none
}

TEST(Ros2Convert, IntrinsicsFromK) {
  sensor_msgs::msg::CameraInfo info;
  info.width(640), info.height(480);
  info.k({500, 0, 320.5, 0, 510, 240.5, 0, 0, 1});
  const auto k = r2::intrinsics_from_camera_info(info);
  EXPECT_EQ(k.width(), 640u);
  EXPECT_EQ(k.height(), 480u);
  EXPECT_FLOAT_EQ(k.fx(), 500.0f);
  EXPECT_FLOAT_EQ(k.fy(), 510.0f);
  EXPECT_FLOAT_EQ(k.cx(), 320.5f);
  EXPECT_FLOAT_EQ(k.cy(), 240.5f);
  info.k({0, 0, 320, 0, 0, 240, 0, 0, 1});  // an uncalibrated driver publishes zeros
  EXPECT_EQ(error_of([&] { r2::intrinsics_from_camera_info(info); }),
            "camera info: focal lengths k[0] = 0.000000, k[4] = 0.000000 (must be finite and > 0)");
  info.k({500, 0, 320, 0, 500, 240, 0, 0, 1});
  info.binning_x(2);
  EXPECT_NE(error_of([&] { r2::intrinsics_from_camera_info(info); }).find("binning 2x0 is not supported"),
            std::string::npos);
}

TEST(Ros2Convert, BaseLinkAndOpticalFramesBecomeOurCameraPose) {
  // A robot at (1, 2, 0) facing world +y (yaw 90 deg), camera 1.2 m up, 0.1 m forward, level.
  Eigen::Isometry3d T_world_base = Eigen::Isometry3d::Identity();
  T_world_base.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T_world_base.translation() = Eigen::Vector3d(1, 2, 0);
  r2::CameraMount mount;
  mount.xyz = Eigen::Vector3d(0.1, 0, 1.2);
  const Eigen::Isometry3f T = r2::T_world_cam(r2::pose_from_ros(r2::pose_to_ros(T_world_base)), mount);
  // Ours: camera x right, y down, z forward (optical axis), world z up.
  EXPECT_TRUE(T.translation().isApprox(Eigen::Vector3f(1, 2.1f, 1.2f), 1e-6f));
  EXPECT_TRUE((T.linear() * Eigen::Vector3f::UnitZ()).isApprox(Eigen::Vector3f::UnitY(), 1e-6f));   // forward = +y
  EXPECT_TRUE((T.linear() * Eigen::Vector3f::UnitX()).isApprox(Eigen::Vector3f::UnitX(), 1e-6f));   // right = +x
  EXPECT_TRUE((T.linear() * Eigen::Vector3f::UnitY()).isApprox(-Eigen::Vector3f::UnitZ(), 1e-6f));  // down = -z
  // Pitched down by 0.3 rad (positive pitch about base y tilts x forward towards -z).
  mount.rpy = Eigen::Vector3d(0, 0.3, 0);
  const Eigen::Isometry3f P = r2::T_world_cam(Eigen::Isometry3d::Identity(), mount);
  EXPECT_NEAR((P.linear() * Eigen::Vector3f::UnitZ()).z(), -std::sin(0.3f), 1e-6f);

  geometry_msgs::msg::Pose bad;
  bad.orientation().w(0.5);
  EXPECT_NE(error_of([&] { r2::pose_from_ros(bad); }).find("has norm 0.5"), std::string::npos);
}

TEST(Ros2Convert, TwistFollowsRep103) {
  EXPECT_EQ(r2::twist_for_action(insightmap::wire::ACT_FORWARD, 0.3, 0.5).linear().x(), 0.3);
  EXPECT_EQ(r2::twist_for_action(insightmap::wire::ACT_TURN_LEFT, 0.3, 0.5).angular().z(), 0.5);
  EXPECT_EQ(r2::twist_for_action(insightmap::wire::ACT_TURN_RIGHT, 0.3, 0.5).angular().z(), -0.5);
  const auto stop = r2::twist_for_action(insightmap::wire::ACT_STOP, 0.3, 0.5);
  EXPECT_EQ(stop.linear().x(), 0.0);
  EXPECT_EQ(stop.angular().z(), 0.0);
}

TEST(Ros2Convert, TheServerSeesTheNativeRobotsPoseThroughTheBaseLinkRoundTrip) {
  // The simulated ROS robot publishes T_world_base = T_world_cam * T_base_cam^-1 and the bridge
  // sends T_world_base * T_base_cam: what the server decodes (pose_from_wire) must be the pose the
  // native robot sends for the same T_world_cam, to float precision. Not bit for bit: the quaternion
  // of the ROS message re-orthonormalises the float rotation, which can move the last float bit.
  r2::CameraMount mount;
  mount.xyz = Eigen::Vector3d(0.1, -0.05, 1.2);
  mount.rpy = Eigen::Vector3d(0.01, 0.2, -0.1);
  std::srand(7);
  for (int i = 0; i < 200; ++i) {
    Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
    T.linear() = Eigen::Quaternionf::UnitRandom().toRotationMatrix();
    T.translation() = Eigen::Vector3f::Random() * 10.0f;
    const Eigen::Isometry3d T_world_base = T.cast<double>() * r2::T_base_cam(mount).inverse();
    const Eigen::Isometry3f back = r2::T_world_cam(r2::pose_from_ros(r2::pose_to_ros(T_world_base)), mount);
    namespace ip = insightmap::protocol;
    const Eigen::Isometry3f via_bridge = ip::pose_from_wire(ip::pose_to_wire(back), "pose");
    const Eigen::Isometry3f native = ip::pose_from_wire(ip::pose_to_wire(T), "pose");
    // 1e-6: a few float ulps of a unit rotation; positions up to 10 m carry ~1e-6 m of float rounding.
    EXPECT_LT((via_bridge.linear() - native.linear()).cwiseAbs().maxCoeff(), 1e-6f) << i;
    EXPECT_LT((via_bridge.translation() - native.translation()).cwiseAbs().maxCoeff(), 4e-6f) << i;
  }
}
