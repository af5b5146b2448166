find_package(Threads REQUIRED)
# fma_peak: the CPU's float32 multiply-add peak and the float32 boost floor it implies. Its
# SIMD loops are compiled per function (target attributes) and run after a CPU check.
add_executable(fma_peak fma_peak.cpp)
target_include_directories(fma_peak PRIVATE ${PROJECT_SOURCE_DIR}/src/core)
target_link_libraries(fma_peak PRIVATE featurebooster featurebooster_warnings CLI11::CLI11 Threads::Threads)

# kernel_gflops: the fast engine's dense kernels in GFLOP/s, per ISA and precision.
add_executable(kernel_gflops kernel_gflops.cpp)
target_include_directories(kernel_gflops PRIVATE ${PROJECT_SOURCE_DIR}/src/core)
target_link_libraries(kernel_gflops PRIVATE featurebooster_core featurebooster_warnings)
