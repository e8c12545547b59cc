# clients/: the InsightMap client library (docs/clients.md) and its command-line tools.
#   insightmap_clients        DDS client (discovery, handshake, typed calls, retries, resume),
#                             child-process helper, latency statistics and figures.
#   insightmap_clients_robot  the simulated robot (episodes of the embedded benchmark through the
#                             server); needs the eval harness.
insightmap_add_library(clients
  SOURCES src/client.cpp src/local_http.cpp src/process.cpp src/stats.cpp
  DEPS insightmap::protocol nlohmann_json::nlohmann_json opencv_core opencv_imgproc opencv_imgcodecs
       Threads::Threads)

# Procedural scenes rendered client-side for upload, and their object boxes (qa / ground / bench).
insightmap_add_library(clients_scenes
  SOURCES src/scenes.cpp
  DEPS insightmap::clients insightmap::spatial insightmap::eval)

insightmap_add_library(clients_robot
  SOURCES src/robot.cpp
  DEPS insightmap::clients insightmap::eval_harness insightmap::tasks insightmap::spatial)

insightmap_add_binary(insightmap-robot SOURCES tools/robot.cpp DEPS insightmap::clients_robot CLI11::CLI11)
insightmap_add_binary(insightmap-qa SOURCES tools/qa.cpp DEPS insightmap::clients_scenes insightmap::data
                      CLI11::CLI11)
insightmap_add_binary(insightmap-ground SOURCES tools/ground.cpp DEPS insightmap::clients_scenes insightmap::data
                      CLI11::CLI11)

# ROS 2 topic interface (docs/ros2.md): message conversions and the bridge; insightmap-ros2.
insightmap_add_library(ros2
  SOURCES src/ros2.cpp src/ros2_bridge.cpp
  DEPS insightmap::clients insightmap_ros2_wire)
insightmap_add_binary(insightmap-ros2 SOURCES tools/ros2.cpp DEPS insightmap::ros2 CLI11::CLI11)
