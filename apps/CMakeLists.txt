# App code shared by the tool and the trainer: running colmap, scenes with known cameras.
add_library(featurebooster_colmap_runner STATIC colmap_boost/colmap_runner.cpp colmap_boost/multiview_scene.cpp)
target_link_libraries(featurebooster_colmap_runner PUBLIC featurebooster PRIVATE opencv_imgcodecs opencv_imgproc
                      featurebooster_warnings)

add_subdirectory(colmap_boost)
if(TARGET featurebooster_torch)
  add_executable(featurebooster_train featurebooster_train/main.cpp featurebooster_train/views.cpp
                 featurebooster_train/multiview_pairs.cpp)
  target_link_libraries(featurebooster_train PRIVATE featurebooster_torch featurebooster_colmap_runner
                        opencv_imgcodecs opencv_features2d CLI11::CLI11)
  install(TARGETS featurebooster_train RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
endif()
