# train/: insightmap-train (docs/training.md) — objectives, AdamW + schedule, mixture sampler,
# DAgger, checkpoints with exact resume, progress/metrics/loss curve, MPI data parallelism.
insightmap_add_library(train
  SOURCES
    src/config.cpp
    src/optim.cpp
    src/mixture.cpp
    src/checkpoint.cpp
    src/dist.cpp
    src/progress.cpp
    src/trainer.cpp
    src/evaluate.cpp
    src/probe.cpp
    src/loss_weights.cpp
    src/closed_loop.cpp
    src/dagger.cpp
  DEPS insightmap::data insightmap::tasks insightmap::model insightmap::eval insightmap::eval_harness
       nlohmann_json::nlohmann_json
       opencv_core opencv_imgproc opencv_imgcodecs
  PRIVATE_DEPS OpenMP::OpenMP_CXX)
if(TARGET MPI::MPI_CXX)
  target_link_libraries(insightmap_train PRIVATE MPI::MPI_CXX)
  target_compile_definitions(insightmap_train PRIVATE INSIGHTMAP_HAVE_MPI=1)
endif()

insightmap_add_binary(insightmap-train SOURCES tools/train.cpp DEPS insightmap::train CLI11::CLI11)
