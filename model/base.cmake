insightmap_add_library(model_base
  SOURCES src/safetensors.cpp src/manifest.cpp src/param_store.cpp src/config.cpp src/sgemm.cpp src/sgemm_avx512.cpp src/vecmath_avx512.cpp
  DEPS Eigen3::Eigen nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX insightmap::foundation)
# The project's AVX-512 kernels: only these files are compiled for AVX-512, and they run only where
# the CPU reports it at run time (kernels::use_avx512, sgemm.cpp), so the build stays portable.
# GCC 12 reports a false -Wmaybe-uninitialized inside its own masked AVX-512 intrinsics.
set_source_files_properties(src/sgemm_avx512.cpp src/vecmath_avx512.cpp PROPERTIES COMPILE_OPTIONS
  "-mavx512f;-mavx512bw;-mavx512vl;-mavx512dq;-mfma;-Wno-maybe-uninitialized")
