# Fuzz targets (issue 18). Each fuzz_<name>.cpp defines LLVMFuzzerTestOneInput over one parser of
# untrusted bytes and is built one of two ways:
#
#   default build (any compiler): linked with replay_main.cpp into build/bin/tests/fuzz_<name>, a
#     ctest (label unit) that runs every file of corpus/<name>/ (which must hold at least one) and
#     of crashes/<name>/ (the regressions, may be empty) through the target.
#   INSIGHTMAP_FUZZ=ON with clang (scripts/run-fuzz, tree build-fuzz/): linked with libFuzzer,
#     AddressSanitizer and UBSan; a ctest (label fuzz, outside the default run) fuzzes for
#     INSIGHTMAP_FUZZ_SECONDS over the corpus, writing what it finds under build-fuzz/fuzz/<name>/.
#     The libraries under test get coverage and sanitizers from CMAKE_CXX_FLAGS, which
#     scripts/run-fuzz sets (-fsanitize=fuzzer-no-link,address,undefined).
option(INSIGHTMAP_FUZZ "Build the fuzz targets with libFuzzer + ASan + UBSan (clang; scripts/run-fuzz)" OFF)
set(INSIGHTMAP_FUZZ_SECONDS 60 CACHE STRING "Seconds each fuzz target runs under ctest -L fuzz")

if(INSIGHTMAP_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "INSIGHTMAP_FUZZ=ON needs clang (libFuzzer); the C++ compiler is "
                        "${CMAKE_CXX_COMPILER_ID}. Configure with CC=clang CXX=clang++, or run scripts/run-fuzz.")
  endif()
  if(NOT CMAKE_CXX_FLAGS MATCHES "fuzzer-no-link")
    message(WARNING "INSIGHTMAP_FUZZ=ON without -fsanitize=fuzzer-no-link in CMAKE_CXX_FLAGS: the libraries "
                    "under test get no coverage instrumentation, so libFuzzer sees only the harnesses "
                    "(scripts/run-fuzz sets it)")
  endif()
endif()

# Builds every fuzz target: cmake --build build-fuzz --target insightmap_fuzz
add_custom_target(insightmap_fuzz)
if(NOT INSIGHTMAP_FUZZ)
  # The replay main, compiled once for all targets.
  add_library(insightmap_fuzz_replay OBJECT replay_main.cpp)
  target_link_libraries(insightmap_fuzz_replay PRIVATE insightmap_flags)
endif()

# insightmap_add_fuzz_target(<name> DEPS <targets...>): fuzz_<name>.cpp, corpus/<name>/, crashes/<name>/.
function(insightmap_add_fuzz_target name)
  cmake_parse_arguments(ARG "" "" "DEPS" ${ARGN})
  set(target fuzz_${name})
  set(corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  set(crashes ${CMAKE_CURRENT_SOURCE_DIR}/crashes/${name})
  if(INSIGHTMAP_FUZZ)
    add_executable(${target} fuzz_${name}.cpp)
    target_compile_options(${target} PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
    target_link_options(${target} PRIVATE -fsanitize=fuzzer,address,undefined)
    # New inputs go to a directory of the build tree (libFuzzer writes to its first corpus
    # directory), never into the committed seeds; crash inputs to artifacts/.
    set(work ${CMAKE_BINARY_DIR}/fuzz/${name})
    file(MAKE_DIRECTORY ${work}/new ${work}/artifacts)
    add_test(NAME ${target}
             COMMAND ${target} ${work}/new ${corpus} ${crashes}
                     -max_total_time=${INSIGHTMAP_FUZZ_SECONDS} -rss_limit_mb=2048 -malloc_limit_mb=1024
                     -timeout=10 -print_final_stats=1 -artifact_prefix=${work}/artifacts/)
    math(EXPR timeout "${INSIGHTMAP_FUZZ_SECONDS} + 120")
    set_tests_properties(${target} PROPERTIES LABELS fuzz TIMEOUT ${timeout})
  else()
    add_executable(${target} fuzz_${name}.cpp)
    target_link_libraries(${target} PRIVATE insightmap_fuzz_replay)
    add_test(NAME ${target} COMMAND ${target} ${corpus} ${crashes})
    set_tests_properties(${target} PROPERTIES LABELS unit TIMEOUT 120)
  endif()
  set_target_properties(${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin/tests)
  target_include_directories(${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${target} PRIVATE insightmap_flags ${ARG_DEPS})
  add_dependencies(insightmap_fuzz ${target})
endfunction()

find_package(ZLIB REQUIRED)

# In the priority order of issue 18: the wire, the model's files, configs, scene and corpus files,
# public datasets, the model-output parsers.
insightmap_add_fuzz_target(wire_request DEPS insightmap::protocol insightmap::tokenizer)
insightmap_add_fuzz_target(image_decode DEPS insightmap::protocol)
insightmap_add_fuzz_target(reply_filter DEPS insightmap::protocol)
insightmap_add_fuzz_target(safetensors DEPS insightmap::model_base)
insightmap_add_fuzz_target(tokenizer_json DEPS insightmap::tokenizer)
insightmap_add_fuzz_target(model_config DEPS insightmap::model_base)
insightmap_add_fuzz_target(task_config DEPS insightmap::tasks)
insightmap_add_fuzz_target(server_config DEPS insightmap::server)
insightmap_add_fuzz_target(ply DEPS insightmap::spatial)
insightmap_add_fuzz_target(shard DEPS insightmap::data ZLIB::ZLIB)
insightmap_add_fuzz_target(vln_episodes DEPS insightmap::data)
insightmap_add_fuzz_target(scanqa DEPS insightmap::data)
insightmap_add_fuzz_target(sqa3d DEPS insightmap::data)
insightmap_add_fuzz_target(scanrefer DEPS insightmap::data)
insightmap_add_fuzz_target(action_parse DEPS insightmap::tasks)
insightmap_add_fuzz_target(grounding_parse DEPS insightmap::tasks)
insightmap_add_fuzz_target(answer_parse DEPS insightmap::tasks)
