# App code shared by the tool and the trainer: running colmap, scenes with known cameras.
add_library(featurebooster_colmap_runner STATIC colmap_boost/colmap_runner.cpp colmap_boost/colmap_version.cpp
            colmap_boost/multiview_scene.cpp)
target_link_libraries(featurebooster_colmap_runner PUBLIC featurebooster PRIVATE opencv_imgcodecs opencv_imgproc
                      featurebooster_warnings)

# The trainer's rendered scenes; a library of its own so that tests reach it without LibTorch.
add_library(featurebooster_scene_renderer STATIC featurebooster_train/scene_renderer.cpp)
target_include_directories(featurebooster_scene_renderer PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(featurebooster_scene_renderer PUBLIC featurebooster opencv_core
                      PRIVATE opencv_imgcodecs opencv_imgproc featurebooster_warnings)

add_subdirectory(colmap_boost)
if(TARGET featurebooster_torch)
  add_executable(featurebooster_train featurebooster_train/main.cpp featurebooster_train/views.cpp
                 featurebooster_train/multiview_pairs.cpp)
  target_link_libraries(featurebooster_train PRIVATE featurebooster_torch featurebooster_colmap_runner
                        featurebooster_scene_renderer opencv_imgcodecs opencv_features2d CLI11::CLI11)
  install(TARGETS featurebooster_train RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
endif()
