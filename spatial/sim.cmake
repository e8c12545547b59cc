# Simulation half of spatial/: scene + PLY I/O, procedural apartments, Embree renderer, view
# selection, navigation grid + geodesics + expert, simulator, R2R-CE episodes.
# Included from spatial/CMakeLists.txt (CMAKE_CURRENT_SOURCE_DIR = spatial/).
find_package(ZLIB REQUIRED)  # .json.gz episode files

insightmap_add_library(spatial
  SOURCES
    ${CMAKE_CURRENT_SOURCE_DIR}/src/scene.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/ply.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/camera.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/renderer.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/procedural.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/procedural_shapes.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/navgrid.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/expert.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/simulator.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/episode.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/src/view_selection.cpp
  DEPS Eigen3::Eigen embree opencv_core opencv_imgproc opencv_imgcodecs nlohmann_json::nlohmann_json
       insightmap::foundation
  PRIVATE_DEPS ZLIB::ZLIB)

insightmap_add_binary(insightmap-scene
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/tools/scene_cli.cpp
  DEPS insightmap::spatial insightmap::fusion CLI11::CLI11)
# --bench records what it measured: the commit (at configure time) and the build flags.
string(TOUPPER "${CMAKE_BUILD_TYPE}" CMAKE_BUILD_TYPE_UPPER)
execute_process(COMMAND git rev-parse --short HEAD WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
                OUTPUT_VARIABLE INSIGHTMAP_SIM_COMMIT OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT INSIGHTMAP_SIM_COMMIT)
  set(INSIGHTMAP_SIM_COMMIT unknown)
endif()
target_compile_definitions(insightmap-scene PRIVATE
  INSIGHTMAP_SIM_COMMIT="${INSIGHTMAP_SIM_COMMIT}"
  INSIGHTMAP_SIM_BUILD="${CMAKE_BUILD_TYPE} ${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${CMAKE_BUILD_TYPE_UPPER}}")
