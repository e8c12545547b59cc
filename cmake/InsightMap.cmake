# Project-wide helpers. One scheme for every module:
#   <module>/include/insightmap/<module>/*.hpp   public headers  (#include "insightmap/<module>/x.hpp")
#   <module>/src/*.cpp                           implementation
#   <module>/tools/*.cpp                         thin mains of the module's binaries
#   tests/<module>/*.cpp                         its tests
# Target names: insightmap_<module>, alias insightmap::<module>.

add_library(insightmap_flags INTERFACE)
# Eigen's large matrix products go to Debian's OpenBLAS (EIGEN_USE_BLAS). OpenBLAS picks its kernel
# for the CPU at run time (DYNAMIC_ARCH), so a portable build still multiplies with AVX2/AVX-512
# where the CPU has them; Eigen alone would be limited to the SSE2 it was compiled for (about 2x
# slower on the model benchmark). Defined for every project translation unit, so all instantiations
# of Eigen's products agree.
find_library(OPENBLAS_LIBRARY openblas REQUIRED)
target_compile_definitions(insightmap_flags INTERFACE EIGEN_USE_BLAS)
target_link_libraries(insightmap_flags INTERFACE ${OPENBLAS_LIBRARY})
target_compile_options(insightmap_flags INTERFACE -Wall -Wextra -Wshadow=local -Wnon-virtual-dtor)
if(INSIGHTMAP_WERROR)
  target_compile_options(insightmap_flags INTERFACE -Werror)
endif()
if(INSIGHTMAP_NATIVE)
  # GCC 12 reports a false -Wmaybe-uninitialized inside Eigen's AVX-512 GEMM kernels.
  target_compile_options(insightmap_flags INTERFACE -march=native -Wno-maybe-uninitialized)
endif()
if(INSIGHTMAP_SANITIZER STREQUAL "address")
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
elseif(INSIGHTMAP_SANITIZER STREQUAL "thread")
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
elseif(NOT INSIGHTMAP_SANITIZER STREQUAL "")
  message(FATAL_ERROR "INSIGHTMAP_SANITIZER='${INSIGHTMAP_SANITIZER}'; valid: '', address, thread")
endif()

# insightmap_add_library(<module> SOURCES a.cpp ... DEPS <targets...>)
function(insightmap_add_library module)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS;PRIVATE_DEPS" ${ARGN})
  set(target insightmap_${module})
  add_library(${target} STATIC ${ARG_SOURCES})
  add_library(insightmap::${module} ALIAS ${target})
  target_include_directories(${target} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  # OpenBLAS is listed after each project library so the linker (Debian links --as-needed) sees it
  # after the objects whose Eigen products call sgemm_.
  target_link_libraries(${target} PUBLIC ${ARG_DEPS} ${OPENBLAS_LIBRARY} PRIVATE insightmap_flags ${ARG_PRIVATE_DEPS})
endfunction()

# insightmap_add_binary(<name> SOURCES main.cpp DEPS <targets...>) -> build/bin/<name>
function(insightmap_add_binary name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE insightmap_flags ${ARG_DEPS})
endfunction()

# insightmap_add_test(<name> SOURCES t.cpp DEPS <targets...> LABELS unit|integration|slow [fault] [security]
#                     [ARGS ...] [TIMEOUT s] [ENVIRONMENT k=v ...])
# A GoogleTest executable build/bin/tests/<name>, registered as one ctest.
# Data shipped with the tests is reachable through INSIGHTMAP_TEST_DATA (tests/data) and
# binaries through INSIGHTMAP_BIN_DIR (build/bin), both passed as compile definitions.
function(insightmap_add_test name)
  cmake_parse_arguments(ARG "" "TIMEOUT" "SOURCES;DEPS;LABELS;ARGS;ENVIRONMENT" ${ARGN})
  if(NOT ARG_LABELS)
    message(FATAL_ERROR "test ${name}: LABELS is required (unit, integration or slow)")
  endif()
  foreach(label IN LISTS ARG_LABELS)
    if(NOT label MATCHES "^(unit|integration|slow|fault|security)$")
      message(FATAL_ERROR "test ${name}: unknown label '${label}'; known: unit, integration, slow, fault, security")
    endif()
  endforeach()
  add_executable(${name} ${ARG_SOURCES})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin/tests)
  target_link_libraries(${name} PRIVATE insightmap_flags ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    INSIGHTMAP_TEST_DATA="${CMAKE_SOURCE_DIR}/tests/data"
    INSIGHTMAP_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    INSIGHTMAP_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
  add_test(NAME ${name} COMMAND ${name} ${ARG_ARGS})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 300)
  endif()
  set_tests_properties(${name} PROPERTIES LABELS "${ARG_LABELS}" TIMEOUT ${ARG_TIMEOUT})
  if(ARG_ENVIRONMENT)
    set_tests_properties(${name} PROPERTIES ENVIRONMENT "${ARG_ENVIRONMENT}")
  endif()
endfunction()

# insightmap_add_command_test(<name> COMMAND ... LABELS ... [TIMEOUT s])
# A ctest that runs a project binary (or script) and passes on exit code 0.
function(insightmap_add_command_test name)
  cmake_parse_arguments(ARG "" "TIMEOUT" "COMMAND;LABELS" ${ARGN})
  add_test(NAME ${name} COMMAND ${ARG_COMMAND})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 300)
  endif()
  set_tests_properties(${name} PROPERTIES LABELS "${ARG_LABELS}" TIMEOUT ${ARG_TIMEOUT})
endfunction()
