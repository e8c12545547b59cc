// ROS 2 messages <-> InsightMap types, for the insightmap-ros2 bridge (docs/ros2.md).
//
// Frames (docs/ros2.md, "Frames"):
//   * ROS world (odom / map, REP-105) and ours (docs/spatial-sim.md): right-handed, z up, metres.
//     They are taken to be the same frame: T_world_base is the Odometry / PoseStamped pose as is.
//   * ROS body frame base_link (REP-103): x forward, y left, z up.
//   * ROS camera optical frame (REP-103, sensor_msgs/CameraInfo): x right, y down, z forward; this
//     is our camera frame (OpenCV). The camera's mount on the base (CameraMount) gives
//     T_base_cam = Translation(xyz) * R(roll, pitch, yaw of the camera link) * R_link_optical, with
//     R_link_optical the fixed rotation of ROS's <camera>_link -> <camera>_optical_frame.
//   * Sent to the server: T_world_cam = T_world_base * T_base_cam (protocol's camera-to-world pose).
//
// Every conversion of outside input throws InputError with a message that names the bad value and,
// where there are any, the valid choices.
#pragma once

#include "insightmap/protocol/wire.hpp"
#include "insightmap/ros2/geometry_msgs.h"
#include "insightmap/ros2/nav_msgs.h"
#include "insightmap/ros2/sensor_msgs.h"
#include "insightmap/ros2/std_msgs.h"

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include <cstdint>
#include <stdexcept>
#include <string>

namespace insightmap::clients::ros2 {

struct InputError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

// The DDS topic of ROS topic `name` under namespace `ns` (rmw convention: "rt" + the fully
// qualified name). A name starting with '/' is absolute and ignores `ns`; "~" is not supported.
// ("/robot1", "camera/image") -> "rt/robot1/camera/image"; ("", "odom") -> "rt/odom".
// Throws std::invalid_argument naming a name with characters ROS does not allow.
std::string dds_topic(const std::string& ns, const std::string& name);

// builtin_interfaces/Time <-> nanoseconds since the epoch of the stamp's clock.
std::int64_t stamp_ns(const builtin_interfaces::msg::Time& t);
builtin_interfaces::msg::Time stamp_from_ns(std::int64_t ns);

// sensor_msgs/Image colour -> CV_8UC3 in RGB order. Encodings rgb8, bgr8; `step` may exceed
// width*3 (row padding) but not be smaller; data must hold height*step bytes.
cv::Mat colour_from_image(const sensor_msgs::msg::Image& image);
// sensor_msgs/Image depth -> CV_32FC1 metres along the optical axis, 0 = no measurement.
// 16UC1 (millimetres, 0 = none) or 32FC1 (metres; NaN / +-Inf / <= 0 are "no measurement" as in
// REP-118, mapped to 0 because the protocol rejects non-finite depth). Either endianness.
cv::Mat depth_from_image(const sensor_msgs::msg::Image& image);
// CV_8UC3 RGB -> sensor_msgs/Image rgb8.
sensor_msgs::msg::Image image_from_rgb(const cv::Mat& rgb, const builtin_interfaces::msg::Time& stamp,
                                       const std::string& frame_id);

// sensor_msgs/CameraInfo -> pinhole intrinsics from k (fx = k[0], cx = k[2], fy = k[4], cy = k[5]).
// The images are taken to be rectified (distortion d is not applied). Binning other than 0/1 and a
// region of interest are refused (not supported), as are non-positive or non-finite focal lengths.
wire::CameraIntrinsics intrinsics_from_camera_info(const sensor_msgs::msg::CameraInfo& info);

// Where the camera sits on the robot: its link's position (metres) and roll/pitch/yaw (radians,
// fixed axes x, y, z) in base_link. Zero = the camera looks along base x at the base origin.
struct CameraMount {
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
  Eigen::Vector3d rpy = Eigen::Vector3d::Zero();
};
// The camera optical frame in base_link.
Eigen::Isometry3d T_base_cam(const CameraMount& mount);
// geometry_msgs/Pose (T_world_base) -> Isometry. The quaternion must be finite and unit within 1e-3
// (InputError naming it); the position finite.
Eigen::Isometry3d pose_from_ros(const geometry_msgs::msg::Pose& pose);
geometry_msgs::msg::Pose pose_to_ros(const Eigen::Isometry3d& T);
// T_world_cam = T_world_base * T_base_cam(mount), as the protocol's float pose.
Eigen::Isometry3f T_world_cam(const Eigen::Isometry3d& T_world_base, const CameraMount& mount);

// A velocity command for an action: forward -> linear.x = speed (m/s), turn left / right ->
// angular.z = +-turn_rate (rad/s, REP-103: positive is counter-clockwise seen from above),
// stop / unparsed -> zero. Held for amount / speed (or amount / turn_rate) seconds by the robot.
geometry_msgs::msg::Twist twist_for_action(wire::ActionType action, double speed_mps, double turn_rate_rps);

}  // namespace insightmap::clients::ros2
