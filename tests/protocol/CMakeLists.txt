insightmap_add_test(test_dds_roundtrip
  SOURCES test_dds_roundtrip.cpp
  DEPS insightmap::protocol
  LABELS integration
  TIMEOUT 120)
add_dependencies(test_dds_roundtrip insightmap-dds-probe)

insightmap_add_test(test_wire
  SOURCES test_wire.cpp
  DEPS insightmap::protocol
  LABELS unit
  TIMEOUT 60)
# The generated TypeObject source, to check the build's once-per-process registration step.
target_compile_definitions(test_wire PRIVATE
  INSIGHTMAP_TYPEOBJECT_CXX="${CMAKE_BINARY_DIR}/protocol/generated/insightmap/wire/insightmapTypeObject.cxx")

# ROS 2 message types (protocol/ros2/*.idl) against ROS 2's .msg files in tests/data/ros2.
insightmap_add_test(test_ros2_types
  SOURCES test_ros2_types.cpp
  DEPS insightmap_ros2_wire
  LABELS unit
  TIMEOUT 60)
