# featurebooster::colmap: COLMAP's database (the only code that speaks SQL), boosting and
# matching a database, the ETH benchmark's feature files.
featurebooster_add_module(colmap
  database.cpp
  eth_feature_matrix.cpp
  eth_features.cpp
  output_files.cpp
  steps.cpp)
target_include_directories(featurebooster_colmap PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(featurebooster_colmap PUBLIC featurebooster_core
  PRIVATE SQLite::SQLite3 $<BUILD_INTERFACE:featurebooster_internal>
          $<BUILD_INTERFACE:featurebooster_warnings>)
