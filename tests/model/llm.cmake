# Tests of insightmap_model (model/llm.cmake).
insightmap_add_command_test(parity_bagel_tiny
  COMMAND $<TARGET_FILE:insightmap-parity> ${CMAKE_SOURCE_DIR}/tests/data/bagel-tiny --failures-only
  LABELS unit TIMEOUT 120)
insightmap_add_test(test_llm_ops SOURCES test_llm_ops.cpp DEPS insightmap::model LABELS unit TIMEOUT 60)
insightmap_add_test(test_llm_packed SOURCES test_llm_packed.cpp DEPS insightmap::model LABELS unit TIMEOUT 60)
insightmap_add_test(test_llm_model SOURCES test_llm_model.cpp DEPS insightmap::model LABELS unit TIMEOUT 120)
insightmap_add_test(test_llm_grow SOURCES test_llm_grow.cpp DEPS insightmap::model LABELS unit TIMEOUT 60)
insightmap_add_test(test_checkpoint_manifest SOURCES test_checkpoint_manifest.cpp DEPS insightmap::model LABELS unit TIMEOUT 60)
insightmap_add_test(test_llm_parity SOURCES test_llm_parity.cpp DEPS insightmap::model LABELS unit TIMEOUT 120)
# The kernels, the parity run and the whole-model gradients once more on the portable path (OpenBLAS
# products, Eigen element-wise code), which machines without AVX-512 take.
insightmap_add_test(test_kernels SOURCES test_kernels.cpp DEPS insightmap::model LABELS unit TIMEOUT 60)
target_include_directories(test_kernels PRIVATE ${CMAKE_SOURCE_DIR}/model/src)
# The Vecmath tests exercise the AVX-512 kernels themselves; on a machine without AVX-512 they skip,
# and ctest reports them as skipped (not passed) through their own entry.
set_tests_properties(test_kernels PROPERTIES ENVIRONMENT "GTEST_FILTER=-Vecmath.*")
add_test(NAME test_kernels_avx512 COMMAND test_kernels --gtest_filter=Vecmath.*)
set_tests_properties(test_kernels_avx512 PROPERTIES LABELS unit TIMEOUT 60 SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")
add_test(NAME test_kernels_portable COMMAND test_kernels --gtest_filter=-Vecmath.*)
add_test(NAME test_llm_model_portable COMMAND test_llm_model)
add_test(NAME parity_bagel_tiny_portable
  COMMAND $<TARGET_FILE:insightmap-parity> ${CMAKE_SOURCE_DIR}/tests/data/bagel-tiny --failures-only)
set_tests_properties(test_kernels_portable test_llm_model_portable parity_bagel_tiny_portable PROPERTIES
  LABELS unit TIMEOUT 120 ENVIRONMENT INSIGHTMAP_KERNELS=portable)
