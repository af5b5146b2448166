# The registry is data: src/registry.json is compiled in from a generated source file.
file(READ "${CMAKE_CURRENT_SOURCE_DIR}/registry.json" FEATUREBOOSTER_REGISTRY_JSON)
configure_file(registry_data.cpp.in "${CMAKE_CURRENT_BINARY_DIR}/registry_data.cpp" @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS registry.json)

add_library(featurebooster
  booster.cpp
  colmap_database.cpp
  colmap_steps.cpp
  config.cpp
  eth_features.cpp
  fast/elementwise.cpp
  fast/elementwise_avx2.cpp
  fast/elementwise_avx512.cpp
  fast/fast_network.cpp
  fast/kernels_avx2.cpp
  fast/kernels_avx512.cpp
  fast/kernels_dispatch.cpp
  fast/kernels_generic.cpp
  fast/pack.cpp
  evaluation.cpp
  feature_files.cpp
  file_io.cpp
  output_files.cpp
  geometry.cpp
  matcher.cpp
  model_loading.cpp
  multiview.cpp
  network.cpp
  parallel.cpp
  pickle_state_dict.cpp
  plots.cpp
  safetensors.cpp
  sfm_evaluation.cpp
  torch_checkpoint.cpp
  zip_archive.cpp
  "${CMAKE_CURRENT_BINARY_DIR}/registry_data.cpp")
add_library(featurebooster::featurebooster ALIAS featurebooster)
# Per-ISA kernels: only these files are compiled for AVX2 / AVX-512 and only called after a
# run-time CPU check, so the library runs on any x86-64.
set_source_files_properties(fast/elementwise_avx2.cpp PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
set_source_files_properties(fast/elementwise_avx512.cpp PROPERTIES COMPILE_OPTIONS "-mavx512f")
set_source_files_properties(fast/kernels_avx2.cpp PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma;-mf16c;-mavxvnni")
set_source_files_properties(fast/kernels_avx512.cpp PROPERTIES COMPILE_OPTIONS
  "-mavx512f;-mavx512bw;-mavx512vl;-mavx512dq;-mavx512bf16;-mavx512vnni;-mavx2;-mfma;-mf16c")

target_include_directories(featurebooster
  PUBLIC "$<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>" "$<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>"
  PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(featurebooster
  PUBLIC Eigen3::Eigen opencv_core opencv_features2d opencv_imgproc nlohmann_json::nlohmann_json
  PRIVATE ZLIB::ZLIB SQLite::SQLite3 opencv_calib3d $<BUILD_INTERFACE:featurebooster_warnings>)
target_compile_definitions(featurebooster PRIVATE
  FEATUREBOOSTER_MODEL_DIR="${FEATUREBOOSTER_MODEL_DIR}"
  FEATUREBOOSTER_SOURCE_MODEL_DIR="${PROJECT_SOURCE_DIR}/models")
set_target_properties(featurebooster PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})

install(TARGETS featurebooster EXPORT featureboosterTargets
  LIBRARY DESTINATION "${CMAKE_INSTALL_LIBDIR}"
  ARCHIVE DESTINATION "${CMAKE_INSTALL_LIBDIR}")
