# featurebooster::eval: the HPatches, pose and SfM protocols, their metrics, plots (PNG).
featurebooster_add_module(eval
  evaluation.cpp
  multiview.cpp
  plots.cpp
  sfm_evaluation.cpp)
target_link_libraries(featurebooster_eval PUBLIC featurebooster_core opencv_core
  PRIVATE ZLIB::ZLIB opencv_calib3d opencv_imgproc $<BUILD_INTERFACE:featurebooster_internal>
          $<BUILD_INTERFACE:featurebooster_warnings>)
