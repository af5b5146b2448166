# featurebooster::colmap: COLMAP's database (the only code that speaks SQL), boosting and
# matching a database, the ETH benchmark's feature files, hloc's HDF5 files.
featurebooster_add_module(colmap
  database.cpp
  eth_feature_matrix.cpp
  eth_features.cpp
  hloc_files.cpp
  match_shards.cpp
  output_files.cpp
  steps.cpp)
target_include_directories(featurebooster_colmap PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
# hloc's files through HDF5's C API, private: the public headers never include hdf5.h. FindHDF5
# probes the C library with a C compiler, so C is enabled here (no C sources are built).
enable_language(C)
find_package(HDF5 REQUIRED COMPONENTS C)
# Installed, the static library names HDF5's files themselves, so that projects linking it need
# no FindHDF5 (which wants a C compiler) of their own.
target_link_libraries(featurebooster_colmap PUBLIC featurebooster_core
  PRIVATE SQLite::SQLite3 $<BUILD_INTERFACE:HDF5::HDF5> "$<INSTALL_INTERFACE:${HDF5_C_LIBRARIES}>"
          $<BUILD_INTERFACE:featurebooster_internal> $<BUILD_INTERFACE:featurebooster_warnings>)
