cmake_minimum_required(VERSION 3.16)
project(featurebooster VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# -O3 for Release; no -march: CPU-specific kernels are dispatched at run time.
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

option(FEATUREBOOSTER_BUILD_TESTS "Build the GoogleTest suite" ON)
option(FEATUREBOOSTER_WERROR "Treat compiler warnings as errors" OFF)
option(FEATUREBOOSTER_WITH_TORCH "Build the LibTorch trainer when LibTorch is found" ON)
option(FEATUREBOOSTER_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(FEATUREBOOSTER_WITH_PYTHON "Build the Python module when pybind11 and python3 are found" ON)

include(GNUInstallDirs)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
find_package(nlohmann_json 3 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(CLI11 QUIET CONFIG)

add_library(featurebooster_warnings INTERFACE)
target_compile_options(featurebooster_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
                       -Wconversion -Wno-sign-conversion)
if(FEATUREBOOSTER_WERROR)
  target_compile_options(featurebooster_warnings INTERFACE -Werror)
endif()
if(FEATUREBOOSTER_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

# Where the project's own trained weights are installed; searched for registry names.
set(FEATUREBOOSTER_MODEL_DIR "${CMAKE_INSTALL_FULL_DATADIR}/featurebooster/models")

add_subdirectory(src)
if(FEATUREBOOSTER_WITH_TORCH)
  find_package(Torch QUIET)
  if(Torch_FOUND)
    message(STATUS "LibTorch found: building the trainer's model")
    add_subdirectory(src/torch)
  else()
    message(STATUS "LibTorch not found: the trainer is not built")
  endif()
endif()
add_subdirectory(apps)
add_subdirectory(benchmarks)
if(FEATUREBOOSTER_WITH_PYTHON)
  # Debian's python3, not one a version manager puts first on PATH (-DPython3_EXECUTABLE=...
  # picks another).
  if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python3_EXECUTABLE /usr/bin/python3)
  endif()
  find_package(Python3 COMPONENTS Interpreter Development.Module QUIET)
  if(Python3_FOUND)
    add_subdirectory(python)
  else()
    message(STATUS "python3 development files not found: the Python module is not built")
  endif()
endif()

if(FEATUREBOOSTER_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

include(CMakePackageConfigHelpers)
configure_package_config_file(cmake/featureboosterConfig.cmake.in
  "${CMAKE_CURRENT_BINARY_DIR}/featureboosterConfig.cmake"
  INSTALL_DESTINATION "${CMAKE_INSTALL_LIBDIR}/cmake/featurebooster")
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/featureboosterConfigVersion.cmake"
  COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/featureboosterConfig.cmake"
              "${CMAKE_CURRENT_BINARY_DIR}/featureboosterConfigVersion.cmake"
        DESTINATION "${CMAKE_INSTALL_LIBDIR}/cmake/featurebooster")
install(EXPORT featureboosterTargets NAMESPACE featurebooster::
        DESTINATION "${CMAKE_INSTALL_LIBDIR}/cmake/featurebooster")
install(DIRECTORY include/featurebooster DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}")
install(DIRECTORY models/ DESTINATION "${CMAKE_INSTALL_DATADIR}/featurebooster/models"
        FILES_MATCHING PATTERN "*.safetensors" PATTERN "*.md")
