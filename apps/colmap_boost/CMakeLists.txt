add_executable(colmap_boost
  main.cpp
  convert_command.cpp
  models_command.cpp
  boost_image_command.cpp
  bench_command.cpp)
target_compile_definitions(colmap_boost PRIVATE FEATUREBOOSTER_VERSION="${PROJECT_VERSION}")
target_link_libraries(colmap_boost PRIVATE featurebooster opencv_imgcodecs opencv_imgproc
                      CLI11::CLI11 featurebooster_warnings)
install(TARGETS colmap_boost RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
