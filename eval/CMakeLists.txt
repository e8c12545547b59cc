# eval/: the papers' metrics (docs/eval-metrics.md). Depends only on the foundation.
insightmap_add_library(eval
  SOURCES
    src/text.cpp
    src/ngram.cpp
    src/meteor_normalize.cpp
    src/meteor_wordnet.cpp
    src/meteor.cpp
    src/qa.cpp
    src/nav.cpp
    src/ground.cpp
    src/score_io.cpp
  DEPS nlohmann_json::nlohmann_json
  PRIVATE_DEPS stemmer)

insightmap_add_binary(insightmap-score SOURCES tools/score_cli.cpp DEPS insightmap::eval CLI11::CLI11)

# The benchmark harness (docs/eval-harness.md): closed-loop navigation, static tasks, baselines,
# reports, figures and ablation tables. A library of its own so the metrics above keep depending
# only on the foundation.
find_package(OpenMP REQUIRED)
insightmap_add_library(eval_harness
  SOURCES
    src/harness.cpp
    src/harness_run.cpp
    src/baselines.cpp
    src/report.cpp
    src/figures.cpp
    src/ablation.cpp
  DEPS insightmap::eval insightmap::data insightmap::tasks insightmap::spatial insightmap::model
       opencv_core opencv_imgproc opencv_imgcodecs nlohmann_json::nlohmann_json
  PRIVATE_DEPS OpenMP::OpenMP_CXX insightmap::foundation)

insightmap_add_binary(insightmap-eval SOURCES tools/eval_cli.cpp DEPS insightmap::eval_harness CLI11::CLI11)
insightmap_add_binary(insightmap-ablate SOURCES tools/ablate_cli.cpp DEPS insightmap::eval_harness CLI11::CLI11)
