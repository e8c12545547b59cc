# benchmarks/load: insightmap-bench, the latency / load benchmark of insightmapd (docs/benchmark.md).
insightmap_add_binary(insightmap-bench SOURCES bench.cpp echo.cpp soak.cpp DEPS insightmap::clients_scenes CLI11::CLI11)
