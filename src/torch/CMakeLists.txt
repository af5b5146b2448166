# The trainer's LibTorch model and loss: built only when LibTorch is found.
add_library(featurebooster_torch STATIC torch_model.cpp fastap.cpp training_data.cpp optimizer_state.cpp warm_start.cpp
  teacher.cpp)
target_include_directories(featurebooster_torch PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(featurebooster_torch PUBLIC featurebooster opencv_imgproc ${TORCH_LIBRARIES})
# LibTorch's headers are not warning-clean: warnings stay on for our code only.
target_compile_options(featurebooster_torch PRIVATE -Wall -Wextra)
