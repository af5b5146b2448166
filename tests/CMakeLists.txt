find_package(GTest REQUIRED)
find_package(SQLite3 REQUIRED)

add_library(featurebooster_test_support STATIC test_support.cpp)
target_include_directories(featurebooster_test_support PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}"
                           "${PROJECT_SOURCE_DIR}/src")
target_link_libraries(featurebooster_test_support PUBLIC featurebooster GTest::gtest ZLIB::ZLIB)
target_compile_definitions(featurebooster_test_support PUBLIC
  FEATUREBOOSTER_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
  FEATUREBOOSTER_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp"
  COLMAP_BOOST_PATH="$<TARGET_FILE:colmap_boost>")

set(FEATUREBOOSTER_TESTS
  test_golden)
foreach(name IN LISTS FEATUREBOOSTER_TESTS)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE featurebooster_test_support GTest::gtest_main SQLite::SQLite3
                        featurebooster_warnings)
  add_dependencies(${name} colmap_boost)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endforeach()
