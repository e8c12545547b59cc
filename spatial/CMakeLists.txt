# spatial/: two library targets, one public include directory (include/insightmap/spatial).
#   insightmap_spatial  (sim.cmake)    scene + PLY I/O, procedural apartments, Embree renderer,
#                                      view selection, navigation grid, geodesics, expert, simulator
#   insightmap_fusion   (fusion.cmake) TSDF, RGB-D sequence I/O, top-down map renderer, pose graph
include(${CMAKE_CURRENT_SOURCE_DIR}/sim.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/fusion.cmake)
