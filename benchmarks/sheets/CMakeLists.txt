# benchmarks/sheets: insightmap-map-sheet, PNG contact sheets for checking map legibility by eye and
# whether the map strokes survive a checkpoint's VAE (docs/spatial-fusion.md "Legibility").
insightmap_add_binary(insightmap-map-sheet SOURCES map_sheet.cpp
  DEPS insightmap::data insightmap::tasks insightmap::vision CLI11::CLI11 opencv_imgcodecs)
