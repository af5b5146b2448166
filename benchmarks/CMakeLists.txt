find_package(Threads REQUIRED)
# fma_peak: the CPU's float32 multiply-add peak and the float32 boost floor it implies. Its
# SIMD loops are compiled per function (target attributes) and run after a CPU check.
add_executable(fma_peak fma_peak.cpp)
target_include_directories(fma_peak PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(fma_peak PRIVATE featurebooster featurebooster_warnings CLI11::CLI11 Threads::Threads)
