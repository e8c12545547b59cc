# One folder per module. Labels: unit (fast), integration (starts real processes), slow (excluded
# from the default run). DDS domain ids are assigned per test in docs/development.md.
add_subdirectory(foundation)
add_subdirectory(protocol)
add_subdirectory(model)
add_subdirectory(spatial)
add_subdirectory(tasks)
add_subdirectory(data)
add_subdirectory(eval)
add_subdirectory(train)
add_subdirectory(server)
add_subdirectory(clients)
add_subdirectory(security)
# Fuzz targets: replayed over their corpus as unit tests; fuzzed under label fuzz (scripts/run-fuzz).
add_subdirectory(fuzz)
