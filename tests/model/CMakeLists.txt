# Tests of model/: base.cmake, vision.cmake, llm.cmake (one per library target).
include(${CMAKE_CURRENT_SOURCE_DIR}/base.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/vision.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/llm.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/tokenizer.cmake)
