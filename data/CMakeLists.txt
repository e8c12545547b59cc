# data/: corpus construction (docs/data.md): scenes -> navigation episodes with generated
# instructions replayed in the simulator, static QA / situated QA / grounding on coverage-selected
# views, the shard format + reader used by training, readers of the public dataset formats.
find_package(ZLIB REQUIRED)
insightmap_add_library(data
  SOURCES
    src/example.cpp
    src/shard.cpp
    src/language.cpp
    src/navigation.cpp
    src/static_tasks.cpp
    src/corpus.cpp
    src/sheet.cpp
    src/audit.cpp
    src/public_formats.cpp
  DEPS insightmap::tasks insightmap::spatial insightmap_fusion Eigen3::Eigen opencv_core opencv_imgproc
       opencv_imgcodecs nlohmann_json::nlohmann_json
  PRIVATE_DEPS ZLIB::ZLIB insightmap::foundation)
insightmap_add_binary(insightmap-data SOURCES tools/insightmap_data.cpp DEPS insightmap::data CLI11::CLI11)
