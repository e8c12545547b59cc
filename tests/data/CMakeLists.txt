# Tests of data/ (insightmap_add_test, labels unit / integration / slow).
insightmap_add_test(test_data_shard SOURCES test_data_shard.cpp DEPS insightmap::data LABELS unit TIMEOUT 60)
insightmap_add_test(test_data_generate SOURCES test_data_generate.cpp DEPS insightmap::data LABELS unit TIMEOUT 240)
insightmap_add_test(test_data_public_formats SOURCES test_data_public_formats.cpp DEPS insightmap::data LABELS unit TIMEOUT 60)
insightmap_add_command_test(test_data_cli_help COMMAND $<TARGET_FILE:insightmap-data> --help LABELS unit TIMEOUT 30)
# Bad input exits non-zero with a one-line reason (WILL_FAIL: the ctest passes when the binary fails).
insightmap_add_command_test(test_data_cli_bad_range
  COMMAND $<TARGET_FILE:insightmap-data> build --out ${CMAKE_BINARY_DIR}/tmp-data-bad --scenes 5-2 LABELS unit TIMEOUT 30)
set_tests_properties(test_data_cli_bad_range PROPERTIES WILL_FAIL TRUE)
# End to end through the real binary: build (2 workers) -> stats -> contact sheet.
insightmap_add_command_test(test_data_cli_build_stats_sheet
  COMMAND sh -c "rm -rf '${CMAKE_BINARY_DIR}/tmp-data-cli' && '$<TARGET_FILE:insightmap-data>' build --out '${CMAKE_BINARY_DIR}/tmp-data-cli' --scenes 0-1 --examples 30 --workers 2 --seed 3 --quiet && '$<TARGET_FILE:insightmap-data>' stats '${CMAKE_BINARY_DIR}/tmp-data-cli' && '$<TARGET_FILE:insightmap-data>' sheet '${CMAKE_BINARY_DIR}/tmp-data-cli' --out '${CMAKE_BINARY_DIR}/tmp-data-cli/sheet.png' && test -s '${CMAKE_BINARY_DIR}/tmp-data-cli/sheet.png' && '$<TARGET_FILE:insightmap-data>' text '${CMAKE_BINARY_DIR}/tmp-data-cli' --out '${CMAKE_BINARY_DIR}/tmp-data-cli/text.txt' && grep -q 'Instruction: ' '${CMAKE_BINARY_DIR}/tmp-data-cli/text.txt'"
  LABELS integration TIMEOUT 300)
insightmap_add_test(test_data_audit SOURCES test_data_audit.cpp DEPS insightmap::data LABELS unit TIMEOUT 120)
