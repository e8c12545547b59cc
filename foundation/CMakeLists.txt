# foundation/: what every other module may use and that uses nothing of the project.
#   insightmap_foundation   parallel_for / parallel_chunks: the one way project code runs work on
#                           several threads, with exceptions carried back to the caller;
#                           fits_integer: integer fields of untrusted JSON, checked before conversion
insightmap_add_library(foundation
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/parallel.cpp
  DEPS Threads::Threads nlohmann_json::nlohmann_json)
