# Tests of spatial/: sim.cmake (scene, renderer, navigation) and fusion.cmake (TSDF, maps).
include(${CMAKE_CURRENT_SOURCE_DIR}/sim.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/fusion.cmake)
