# Tests of server/. DDS domains (docs/development.md: 110-149 for server and client tests):
#   110 nav episode, 111 QA + grounding, 112 eight clients, 113 queue/deadline/supersession,
#   114 malformed frames, 115 bounded mode, 116-117 batch QA (cached / uncached), 124 requests during the model load.
# The end-to-end tests run insightmapd-testengine: the same server core and main
# (run_insightmapd) with the test engine of test_engine.hpp instead of the BAGEL engine.

add_library(insightmap_server_testing STATIC test_engine.cpp test_client.cpp)
target_include_directories(insightmap_server_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(insightmap_server_testing PUBLIC insightmap::server PRIVATE insightmap_flags)
target_compile_definitions(insightmap_server_testing PUBLIC
  INSIGHTMAP_SERVER_UNDER_TEST="${CMAKE_BINARY_DIR}/bin/tests/insightmapd-testengine")

add_executable(insightmapd-testengine insightmapd_testengine.cpp)
set_target_properties(insightmapd-testengine PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin/tests)
target_link_libraries(insightmapd-testengine PRIVATE insightmap_flags insightmap_server_testing)

insightmap_add_test(test_scheduler
  SOURCES test_scheduler.cpp
  DEPS insightmap_server_testing
  LABELS unit
  TIMEOUT 60)

# The static-task drift guard: served scene inputs (views, maps, prompt) equal the corpus examples
# pixel for pixel (no DDS: the scene store and the layout in-process).
if(TARGET insightmap_spatial)
  insightmap_add_test(test_scene_drift
    SOURCES test_scene_drift.cpp
    DEPS insightmap::server insightmap::data
    LABELS unit
    TIMEOUT 240)
endif()

insightmap_add_test(test_transport
  SOURCES test_transport.cpp
  DEPS insightmap::server
  LABELS unit
  TIMEOUT 60)

insightmap_add_test(test_scene_store
  SOURCES test_scene_store.cpp
  DEPS insightmap::server
  LABELS unit
  TIMEOUT 60)

insightmap_add_test(test_server_e2e
  SOURCES test_server_e2e.cpp
  DEPS insightmap_server_testing insightmap::clients
  LABELS integration
  TIMEOUT 300)
add_dependencies(test_server_e2e insightmapd-testengine)

insightmap_add_test(test_batch_qa
  SOURCES test_batch_qa.cpp
  DEPS insightmap_server_testing
  LABELS integration
  TIMEOUT 120)
add_dependencies(test_batch_qa insightmapd-testengine)

# The real insightmapd (BAGEL engine) on a random tiny checkpoint it writes itself
# (configs/server/random-tiny-model.json). Domains 118 nav, 119 QA + grounding, 120 eight clients,
# 121 malformed frames, 122-123 batch QA (cached / uncached).
if(TARGET insightmapd)
  insightmap_add_test(test_bagel_e2e
    SOURCES test_bagel_e2e.cpp
    DEPS insightmap_server_testing insightmap::tasks
    LABELS integration
    # The batch-QA case runs 100 questions twice (with and without the prefix cache) on the real
    # model (19 s on the idle 2-core machine); it is its own ctest so it reports its own time and
    # prints the wall-time ratio ([bagel-batch-qa] line).
    ARGS --gtest_filter=-BagelE2E.BatchQaComputesTheScenePrefixOnce
    TIMEOUT 400)
  add_test(NAME test_bagel_e2e_batch_qa COMMAND test_bagel_e2e --gtest_filter=BagelE2E.BatchQaComputesTheScenePrefixOnce)
  set_tests_properties(test_bagel_e2e_batch_qa PROPERTIES LABELS integration TIMEOUT 900)
  target_compile_definitions(test_bagel_e2e PRIVATE
    INSIGHTMAPD_BINARY="$<TARGET_FILE:insightmapd>"
    INSIGHTMAP_RANDOM_MODEL_CONFIG="${CMAKE_SOURCE_DIR}/configs/server/random-tiny-model.json")
  add_dependencies(test_bagel_e2e insightmapd)
endif()
