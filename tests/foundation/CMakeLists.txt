insightmap_add_test(test_packages
  SOURCES test_packages.cpp
  DEPS embree CHOLMOD::CHOLMOD opencv_core opencv_imgcodecs Eigen3::Eigen
  LABELS unit)
insightmap_add_test(test_parallel
  SOURCES test_parallel.cpp
  DEPS insightmap::foundation
  LABELS unit)
