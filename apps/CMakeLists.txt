# App code shared by the tool and the trainer (apps/common): running colmap and knowing its
# versions, scenes with known cameras, the evaluations' feature extraction, option helpers,
# progress, JSON files and result tables.
add_library(featurebooster_app_common STATIC common/cli_options.cpp common/colmap_runner.cpp
            common/colmap_version.cpp common/eval_features.cpp common/multiview_scene.cpp)
target_include_directories(featurebooster_app_common PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/common")
target_link_libraries(featurebooster_app_common PUBLIC featurebooster CLI11::CLI11
                      PRIVATE opencv_features2d opencv_imgcodecs opencv_imgproc featurebooster_warnings)

# The trainer's rendered scenes; a library of its own so that tests reach it without LibTorch.
add_library(featurebooster_scene_renderer STATIC featurebooster_train/scene_renderer.cpp)
target_include_directories(featurebooster_scene_renderer PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(featurebooster_scene_renderer PUBLIC featurebooster opencv_core
                      PRIVATE opencv_imgcodecs opencv_imgproc featurebooster_warnings)

add_subdirectory(colmap_boost)
if(TARGET featurebooster_torch)
  add_executable(featurebooster_train featurebooster_train/main.cpp
                 featurebooster_train/multiview_pairs.cpp featurebooster_train/training_loop.cpp
                 featurebooster_train/training_pairs.cpp featurebooster_train/validation.cpp
                 featurebooster_train/views.cpp featurebooster_train/data_bundle.cpp
                 featurebooster_train/run_data.cpp)
  target_link_libraries(featurebooster_train PRIVATE featurebooster_torch featurebooster_app_common
                        featurebooster_scene_renderer opencv_imgcodecs opencv_features2d CLI11::CLI11
                        ZLIB::ZLIB)
  install(TARGETS featurebooster_train RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
endif()
