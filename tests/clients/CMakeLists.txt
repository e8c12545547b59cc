# Tests of clients/ and benchmarks/load (label integration: each starts a real server process over
# loopback, bounded to well under a minute). DDS domains 130-139 (docs/development.md):
#   130 client calls / retries / resume / version, 131 robot closed loop, 132 qa + ground CLIs,
#   133 bench (+2: its echo anchor), 134 the bench soak, 139 a domain with no server (discovery timeout).
# The server under test is insightmapd-testengine (tests/server): run_insightmapd, the server core,
# DDS transport and scheduler of insightmapd with the deterministic test engine in place of the
# BAGEL engine, so the replies a test expects are known.
set(_clients_server ${CMAKE_BINARY_DIR}/bin/tests/insightmapd-testengine)

insightmap_add_test(test_client
  SOURCES test_client.cpp
  DEPS insightmap::clients
  LABELS integration
  TIMEOUT 90)
target_compile_definitions(test_client PRIVATE INSIGHTMAP_CLIENTS_SERVER="${_clients_server}")
add_dependencies(test_client insightmapd-testengine)

insightmap_add_test(test_robot
  SOURCES test_robot.cpp
  DEPS insightmap::clients_robot
  LABELS integration
  TIMEOUT 120)
target_compile_definitions(test_robot PRIVATE INSIGHTMAP_CLIENTS_SERVER="${_clients_server}")
add_dependencies(test_robot insightmapd-testengine insightmap-robot)

insightmap_add_test(test_qa_ground_cli
  SOURCES test_qa_ground_cli.cpp
  DEPS insightmap::clients_scenes insightmap::data
  LABELS integration
  TIMEOUT 120)
target_compile_definitions(test_qa_ground_cli PRIVATE INSIGHTMAP_CLIENTS_SERVER="${_clients_server}")
add_dependencies(test_qa_ground_cli insightmapd-testengine insightmap-qa insightmap-ground)

insightmap_add_test(test_bench
  SOURCES test_bench.cpp
  DEPS insightmap::clients opencv_imgcodecs
  LABELS integration
  TIMEOUT 420)
target_compile_definitions(test_bench PRIVATE INSIGHTMAP_CLIENTS_SERVER="${_clients_server}")
add_dependencies(test_bench insightmapd-testengine insightmap-bench insightmapd)

# ROS 2 topic interface (docs/ros2.md). test_ros2_convert: the bridge's message conversions (unit).
# test_ros2_bridge: a ROS 2 robot through insightmap-ros2 equals the native robot; DDS domains
# 190 (server) and 191 (the ROS 2 topics); 192 and 193 for the rate / PoseStamped / bounded-mode test;
# 194 and 195 for the episode served by insightmapd with the shipped checkpoint (models/insightmap-tiny).
insightmap_add_test(test_ros2_convert
  SOURCES test_ros2_convert.cpp
  DEPS insightmap::ros2
  LABELS unit
  TIMEOUT 60)

# About 15 s on an idle machine; 100 s seen beside a training run on 2 cores, hence the timeout.
insightmap_add_test(test_ros2_bridge
  SOURCES test_ros2_bridge.cpp
  DEPS insightmap::ros2 insightmap::clients_robot
  LABELS integration
  TIMEOUT 300)
target_compile_definitions(test_ros2_bridge PRIVATE INSIGHTMAP_CLIENTS_SERVER="${_clients_server}")
add_dependencies(test_ros2_bridge insightmapd-testengine insightmapd insightmap-ros2)
