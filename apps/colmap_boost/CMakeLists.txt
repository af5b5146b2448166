add_executable(colmap_boost
  main.cpp
  bench_command.cpp
  boost_image_command.cpp
  convert_command.cpp
  database_commands.cpp
  draw_matches_command.cpp
  eval_features.cpp
  eval_hpatches_command.cpp
  eval_pairs_command.cpp
  export_import_commands.cpp
  match_command.cpp
  models_command.cpp
  pipeline_command.cpp)
target_compile_definitions(colmap_boost PRIVATE FEATUREBOOSTER_VERSION="${PROJECT_VERSION}")
target_link_libraries(colmap_boost PRIVATE featurebooster featurebooster_colmap_runner opencv_imgcodecs opencv_imgproc
                      CLI11::CLI11 featurebooster_warnings)
install(TARGETS colmap_boost RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
