# benchmarks/: products that print figures (JSON + table); never timed tests.
add_subdirectory(load)
add_subdirectory(sheets)
