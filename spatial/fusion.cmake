# insightmap_fusion: TSDF over voxel blocks, RGB-D sequence I/O, top-down map renderer, pose graph.
# Independent of insightmap_spatial (the simulator): it consumes depth/colour images and poses.
insightmap_add_library(fusion
  SOURCES
    ${CMAKE_CURRENT_SOURCE_DIR}/src/tsdf.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/tsdf_mesh.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/rgbd_io.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/map_render.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/pose_graph.cpp
  DEPS Eigen3::Eigen opencv_core opencv_imgproc opencv_imgcodecs nlohmann_json::nlohmann_json
       CHOLMOD::CHOLMOD insightmap::foundation)

# The CLI (not the library) also links the simulator library for its mesh PLY writer (ply.hpp).
insightmap_add_binary(insightmap-fuse SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/tools/fuse_cli.cpp
  DEPS insightmap::fusion insightmap::spatial CLI11::CLI11)
