find_package(GTest REQUIRED)
# The installed library searches only FEATUREBOOSTER_MODEL_PATH and the installed models; the
# build's own tests (and the processes they start) find the source tree's models/ this way.
set(FEATUREBOOSTER_TEST_ENVIRONMENT "FEATUREBOOSTER_MODEL_PATH=${PROJECT_SOURCE_DIR}/models")
find_package(SQLite3 REQUIRED)

add_library(featurebooster_test_support STATIC test_support.cpp colmap_fixture.cpp sql_connection.cpp)
target_include_directories(featurebooster_test_support PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}"
                           "${PROJECT_SOURCE_DIR}/src/core")
target_link_libraries(featurebooster_test_support PUBLIC featurebooster GTest::gtest ZLIB::ZLIB
                      opencv_imgcodecs opencv_imgproc)
target_compile_definitions(featurebooster_test_support PUBLIC
  FEATUREBOOSTER_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
  FEATUREBOOSTER_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp"
  FEATUREBOOSTER_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  COLMAP_BOOST_PATH="$<TARGET_FILE:colmap_boost>")

set(FEATUREBOOSTER_TESTS
  test_booster
  test_cli
  test_colmap
  test_config
  test_eval_commands
  test_evaluation
  test_fast_engine
  test_geometry
  test_golden
  test_matcher
  test_network
  test_parallel
  test_plots
  test_sfm_evaluation
  test_multiview
  test_hloc_files
  test_match_shards
  test_weights)
foreach(name IN LISTS FEATUREBOOSTER_TESTS)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE featurebooster_test_support GTest::gtest_main SQLite::SQLite3
                        featurebooster_warnings)
  add_dependencies(${name} colmap_boost)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "${FEATUREBOOSTER_TEST_ENVIRONMENT}")
endforeach()

# Truncated and mutated weight files must give featurebooster::Error, never a crash. CI runs this
# label in a separate AddressSanitizer build (FEATUREBOOSTER_SANITIZE=ON).
add_executable(test_fuzz_loaders test_fuzz_loaders.cpp)
target_link_libraries(test_fuzz_loaders PRIVATE featurebooster_test_support GTest::gtest_main
                      featurebooster_warnings)
gtest_discover_tests(test_fuzz_loaders DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "${FEATUREBOOSTER_TEST_ENVIRONMENT}" LABELS fuzz)

# What must never be lost or written where it should not be (docs/reliability.md): hostile names,
# concurrent processes on one database, failure order, featureless images, hostile weights and
# configurations. The concurrent cases run real colmap_boost processes.
add_executable(test_reliability test_reliability_database.cpp test_reliability_inputs.cpp)
target_link_libraries(test_reliability PRIVATE featurebooster_test_support GTest::gtest_main
                      SQLite::SQLite3 featurebooster_warnings)
add_dependencies(test_reliability colmap_boost)
gtest_discover_tests(test_reliability DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "${FEATUREBOOSTER_TEST_ENVIRONMENT}" LABELS reliability)

# find_package(featurebooster) from another CMake project, against an installed copy.
add_test(NAME PackageConfig.FindPackageFromAnotherProject
  COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR}
          -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
          -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/tmp/consumer
          -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer_test.cmake)

# The trainer's model and loss, when LibTorch is found.
if(TARGET featurebooster_torch)
  add_executable(test_torch test_torch.cpp)
  target_link_libraries(test_torch PRIVATE featurebooster_test_support featurebooster_torch GTest::gtest_main)
  gtest_discover_tests(test_torch DISCOVERY_TIMEOUT 120 PROPERTIES ENVIRONMENT "${FEATUREBOOSTER_TEST_ENVIRONMENT}")
endif()

# The trainer end to end on ORB: a fixed seed gives the same weights, a resumed run ends where an
# uninterrupted one does, a cache made with other settings is refused, and validation on
# sequences gives eval_hpatches's MMA@3 (plus, where colmap is installed, the SIFT cache check).
find_package(Python3 COMPONENTS Interpreter)
if(TARGET featurebooster_train)
  add_test(NAME Trainer.SeedAndResumeAreReproducible
    COMMAND ${CMAKE_COMMAND} -DTRAIN=$<TARGET_FILE:featurebooster_train>
            -DCOLMAP_BOOST=$<TARGET_FILE:colmap_boost>
            -DPYTHON=${Python3_EXECUTABLE} -DPLOT=${PROJECT_SOURCE_DIR}/scripts/plot_training_log.py
            -DIMAGES=${PROJECT_SOURCE_DIR}/examples/scene
            -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/tmp/trainer
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_trainer_test.cmake)
  # Real pairs of calibrated scenes (--multiview_path), where ../shared holds them.
  add_test(NAME Trainer.RealPairsOfCalibratedScenes
    COMMAND ${CMAKE_COMMAND} -DTRAIN=$<TARGET_FILE:featurebooster_train>
            -DIMAGES=${PROJECT_SOURCE_DIR}/examples/scene
            -DSCENES=${PROJECT_SOURCE_DIR}/../shared/data/multiview-gt
            -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/tmp/trainer_multiview
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_trainer_multiview_test.cmake)
  # Data bundles: a run on one equals the run on the images and scenes that wrote it.
  add_test(NAME Trainer.DataBundleRunsEqualImageRuns
    COMMAND ${CMAKE_COMMAND} -DTRAIN=$<TARGET_FILE:featurebooster_train>
            -DPYTHON=${Python3_EXECUTABLE}
            -DIMAGES=${PROJECT_SOURCE_DIR}/examples/scene
            -DSCENES=${PROJECT_SOURCE_DIR}/../shared/data/multiview-gt
            -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/tmp/trainer_bundle
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_trainer_bundle_test.cmake)
  # Rendered scenes (--rendered_scenes) on ORB: rendered once, trained on, refused when changed.
  add_test(NAME Trainer.RenderedScenes
    COMMAND ${CMAKE_COMMAND} -DTRAIN=$<TARGET_FILE:featurebooster_train>
            -DIMAGES=${PROJECT_SOURCE_DIR}/examples/scene
            -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/tmp/trainer_rendered
            -P ${CMAKE_CURRENT_SOURCE_DIR}/run_trainer_rendered_test.cmake)
endif()

foreach(name IN ITEMS test_kernels test_linear_aft)
  add_executable(${name} ${name}.cpp)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/src/core)
  target_link_libraries(${name} PRIVATE featurebooster GTest::gtest_main featurebooster_warnings)
  gtest_discover_tests(${name} PROPERTIES ENVIRONMENT "${FEATUREBOOSTER_TEST_ENVIRONMENT}")
endforeach()

# docs/cli.md is generated from colmap_boost's --help texts, and the tables of docs/evaluation.md
# from the result JSON files (scripts/generate_cli_docs.py, scripts/results_tables.py; Python 3
# standard library only): these fail, with a diff, when a page and its source disagree.
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME cli_docs_up_to_date
    COMMAND ${Python3_EXECUTABLE} scripts/generate_cli_docs.py --check
            --colmap_boost_path $<TARGET_FILE:colmap_boost> --docs_path docs/cli.md
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  add_test(NAME results_tables_up_to_date
    COMMAND ${Python3_EXECUTABLE} scripts/results_tables.py --check docs/evaluation.md
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
endif()

# The trainer's rendered scenes (no LibTorch needed).
add_executable(test_scene_renderer test_scene_renderer.cpp)
target_link_libraries(test_scene_renderer PRIVATE featurebooster_test_support
                      featurebooster_scene_renderer GTest::gtest_main featurebooster_warnings)
gtest_discover_tests(test_scene_renderer DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "${FEATUREBOOSTER_TEST_ENVIRONMENT}")

# COLMAP's versions (apps/common/colmap_version.hpp): the fixture spells options for each
# binary it runs, and test_colmap_versions checks the mapping and the detection.
target_link_libraries(featurebooster_test_support PUBLIC featurebooster_app_common SQLite::SQLite3)
add_executable(test_colmap_versions test_colmap_versions.cpp)
target_link_libraries(test_colmap_versions PRIVATE featurebooster_test_support GTest::gtest_main
                      SQLite::SQLite3 featurebooster_warnings)
add_dependencies(test_colmap_versions colmap_boost)
gtest_discover_tests(test_colmap_versions DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "${FEATUREBOOSTER_TEST_ENVIRONMENT}")
# Every database layout from COLMAP 3.8 to 4.1, written from each release's schema.
add_executable(test_colmap_schemas test_colmap_schemas.cpp)
target_link_libraries(test_colmap_schemas PRIVATE featurebooster_test_support GTest::gtest_main
                      SQLite::SQLite3 featurebooster_warnings)
add_dependencies(test_colmap_schemas colmap_boost)
gtest_discover_tests(test_colmap_schemas DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "${FEATUREBOOSTER_TEST_ENVIRONMENT}")

# test_hloc_files writes hand-made hloc files with HDF5's C API itself.
find_package(HDF5 REQUIRED COMPONENTS C)
target_link_libraries(test_hloc_files PRIVATE HDF5::HDF5)

# The Slurm chain of scripts/slurm (submit.sh: extract, merge, boost, match, import + verify,
# mapper) on a real one-machine Slurm cluster it starts and stops itself, against one machine's
# run (docs/slurm.md). Needs root and Debian's slurm-wlm and munge; skipped (77) otherwise.
add_test(NAME Slurm.ShardedChainEqualsOneMachine
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm/run_slurm_chain_test.sh $<TARGET_FILE:colmap_boost>
          ${PROJECT_SOURCE_DIR}/../shared)
set_tests_properties(Slurm.ShardedChainEqualsOneMachine PROPERTIES
  LABELS slurm RUN_SERIAL TRUE TIMEOUT 600 SKIP_RETURN_CODE 77)

# The script and Python tests above start the build's binaries too.
get_directory_property(FEATUREBOOSTER_SCRIPT_TESTS TESTS)
set_tests_properties(${FEATUREBOOSTER_SCRIPT_TESTS} PROPERTIES ENVIRONMENT "${FEATUREBOOSTER_TEST_ENVIRONMENT}")

# The Python module's tests (python/tests, pytest): the package from the build tree, the build's
# colmap_boost for the outputs they must equal. No bytecode or pytest cache in the source tree.
if(TARGET featurebooster_python)
  add_test(NAME Python.Module
    COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider ${PROJECT_SOURCE_DIR}/python/tests)
  set_tests_properties(Python.Module PROPERTIES ENVIRONMENT
    "${FEATUREBOOSTER_TEST_ENVIRONMENT};PYTHONPATH=${FEATUREBOOSTER_PYTHON_PACKAGE_DIR};PYTHONDONTWRITEBYTECODE=1;FEATUREBOOSTER_COLMAP_BOOST=$<TARGET_FILE:colmap_boost>;FEATUREBOOSTER_SHARED_DIR=${PROJECT_SOURCE_DIR}/../shared")
endif()

# What colmap_boost export --format hloc writes, read the way hloc's triangulation.py and
# localize_sfm.py read it (pytest, h5py, numpy; skipped where they are missing).
if(Python3_Interpreter_FOUND)
  add_test(NAME Python.HlocFiles
    COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider
            ${CMAKE_CURRENT_SOURCE_DIR}/python/test_hloc_h5.py)
  set_tests_properties(Python.HlocFiles PROPERTIES ENVIRONMENT
    "${FEATUREBOOSTER_TEST_ENVIRONMENT};PYTHONDONTWRITEBYTECODE=1;FEATUREBOOSTER_COLMAP_BOOST=$<TARGET_FILE:colmap_boost>")
  # scripts/scene_from_colmap.py on a real reconstruction of examples/scene (skipped without colmap).
  add_test(NAME Python.SceneFromColmap
    COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider
            ${CMAKE_CURRENT_SOURCE_DIR}/python/test_scene_from_colmap.py)
  set_tests_properties(Python.SceneFromColmap PROPERTIES ENVIRONMENT
    "${FEATUREBOOSTER_TEST_ENVIRONMENT};PYTHONDONTWRITEBYTECODE=1;FEATUREBOOSTER_COLMAP_BOOST=$<TARGET_FILE:colmap_boost>")
  # eth_sfm_scripts/run_benchmark.py --random_seeds and --max_ratio on examples/scene (skipped without colmap).
  add_test(NAME Python.RunBenchmark
    COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider
            ${CMAKE_CURRENT_SOURCE_DIR}/python/test_run_benchmark.py)
  set_tests_properties(Python.RunBenchmark PROPERTIES ENVIRONMENT
    "${FEATUREBOOSTER_TEST_ENVIRONMENT};PYTHONDONTWRITEBYTECODE=1;FEATUREBOOSTER_COLMAP_BOOST=$<TARGET_FILE:colmap_boost>")
  # eth_sfm_scripts/compare_scenes.py: several scenes' run_benchmark.py workspaces in one table.
  add_test(NAME Python.CompareScenes
    COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider
            ${CMAKE_CURRENT_SOURCE_DIR}/python/test_compare_scenes.py)
  set_tests_properties(Python.CompareScenes PROPERTIES ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
endif()
