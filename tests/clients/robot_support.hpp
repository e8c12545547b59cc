// The small robot run the clients' closed-loop tests share (test_robot, test_ros2_bridge): 2
// navigation episodes of 1 val_unseen scene at 64x64, at most 40 low-level steps each.
#pragma once

#include "insightmap/clients/robot.hpp"

namespace insightmap::clients::test_support {

inline RobotConfig small_robot_config(FrameEncoding encoding) {
  RobotConfig c;
  c.bench.split = "val_unseen";
  c.bench.scenes = 1;
  c.bench.episodes = 2;
  c.bench.max_low_steps = 40;
  c.bench.tasks = {insightmap::tasks::TaskKind::navigation};
  c.width = 64;
  c.height = 64;
  c.encoding = encoding;
  return c;
}

}  // namespace insightmap::clients::test_support
