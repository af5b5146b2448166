# A separate project using the installed library, as a SLAM system would.
cmake_minimum_required(VERSION 3.16)
project(featurebooster_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(featurebooster REQUIRED)
add_executable(consumer main.cpp)
# A SLAM system needs only the Booster: core, without SQLite or the evaluation code.
target_link_libraries(consumer PRIVATE featurebooster::core)
# A COLMAP tool links featurebooster::colmap.
add_executable(colmap_consumer colmap_main.cpp)
target_link_libraries(colmap_consumer PRIVATE featurebooster::colmap)
