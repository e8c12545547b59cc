# insightmap_model (alias insightmap::model): BAGEL's MoT decoder, packed sequences, losses, the Bagel
# model, KV-cache inference, flow sampling, AdamW, fixture parity; binaries insightmap-parity and
# insightmap-bench-model.
insightmap_add_library(model
  SOURCES src/ops.cpp src/arena.cpp src/packed.cpp src/decoder.cpp src/bagel.cpp src/inference.cpp
          src/parity.cpp src/adamw.cpp src/packed_weights.cpp src/grow.cpp
  DEPS insightmap_model_base insightmap_vision OpenMP::OpenMP_CXX Threads::Threads)
insightmap_add_binary(insightmap-parity SOURCES tools/parity_cli.cpp DEPS insightmap::model CLI11::CLI11)
insightmap_add_binary(insightmap-bench-model SOURCES tools/bench_model.cpp DEPS insightmap::model CLI11::CLI11)
