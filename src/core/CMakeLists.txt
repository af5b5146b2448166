# featurebooster::core: the registry, weights IO, the reference and fast engines, the Booster,
# the input recipes and the matcher. Eigen, OpenCV core and JSON; no SQLite, no calib3d.

# The registry is data: registry.json is compiled in from a generated source file.
file(READ "${CMAKE_CURRENT_SOURCE_DIR}/registry.json" FEATUREBOOSTER_REGISTRY_JSON)
configure_file(registry_data.cpp.in "${CMAKE_CURRENT_BINARY_DIR}/registry_data.cpp" @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS registry.json)

featurebooster_add_module(core
  booster.cpp
  config.cpp
  fast/distance_scan.cpp
  fast/distance_scan_avx2.cpp
  fast/distance_scan_avx512.cpp
  fast/elementwise.cpp
  fast/elementwise_avx2.cpp
  fast/elementwise_avx512.cpp
  fast/fast_network.cpp
  fast/hamming_scan.cpp
  fast/kernels_avx2.cpp
  fast/kernels_avx512.cpp
  fast/kernels_dispatch.cpp
  fast/kernels_generic.cpp
  fast/pack.cpp
  file_io.cpp
  matcher.cpp
  model_loading.cpp
  network.cpp
  parallel.cpp
  pickle_state_dict.cpp
  recipes.cpp
  safetensors.cpp
  torch_checkpoint.cpp
  zip_archive.cpp
  "${CMAKE_CURRENT_BINARY_DIR}/registry_data.cpp")
# Per-ISA kernels: only these files are compiled for AVX2 / AVX-512 and only called after a
# run-time CPU check, so the library runs on any x86-64.
set_source_files_properties(fast/elementwise_avx2.cpp PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
# The distance scans compute one float expression the same way on every ISA: no FMA contraction.
set_source_files_properties(fast/distance_scan.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
set_source_files_properties(fast/distance_scan_avx2.cpp PROPERTIES COMPILE_OPTIONS "-mavx2;-ffp-contract=off")
set_source_files_properties(fast/distance_scan_avx512.cpp PROPERTIES COMPILE_OPTIONS "-mavx512f;-ffp-contract=off")
set_source_files_properties(fast/elementwise_avx512.cpp PROPERTIES COMPILE_OPTIONS "-mavx512f")
set_source_files_properties(fast/kernels_avx2.cpp PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma;-mf16c;-mavxvnni")
set_source_files_properties(fast/kernels_avx512.cpp PROPERTIES COMPILE_OPTIONS
  "-mavx512f;-mavx512bw;-mavx512vl;-mavx512dq;-mavx512bf16;-mavx512vnni;-mavx2;-mfma;-mf16c")

target_include_directories(featurebooster_core
  PUBLIC "$<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>" "$<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>"
  PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(featurebooster_core
  PUBLIC Eigen3::Eigen opencv_core nlohmann_json::nlohmann_json
  PRIVATE ZLIB::ZLIB $<BUILD_INTERFACE:featurebooster_warnings>)
# Only the installed models folder is compiled in; the build's own tests find the source tree's
# models/ through FEATUREBOOSTER_MODEL_PATH.
target_compile_definitions(featurebooster_core PRIVATE FEATUREBOOSTER_MODEL_DIR="${FEATUREBOOSTER_MODEL_DIR}")
