# The Python module `featurebooster`: bindings of the library (no logic of its own), built
# with Debian's pybind11 for Debian's python3 and installed where that python3 looks.
find_package(pybind11 2.6 CONFIG QUIET)
if(NOT pybind11_FOUND)
  message(STATUS "pybind11 not found: the Python module is not built (apt-get install pybind11-dev)")
  return()
endif()
message(STATUS "Python module for ${Python3_EXECUTABLE} (${Python3_VERSION})")

pybind11_add_module(featurebooster_python MODULE NO_EXTRAS booster_bindings.cpp database_bindings.cpp
                    match_bindings.cpp module.cpp)
set_target_properties(featurebooster_python PROPERTIES OUTPUT_NAME _featurebooster
                      LIBRARY_OUTPUT_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}/featurebooster")
target_link_libraries(featurebooster_python PRIVATE featurebooster_core featurebooster_colmap
                      featurebooster_warnings)

# The package in the build tree (for the tests): the pure-Python files beside the extension.
set(package_files __init__.py __init__.pyi py.typed)
foreach(file IN LISTS package_files)
  configure_file(featurebooster/${file} "${CMAKE_CURRENT_BINARY_DIR}/featurebooster/${file}" COPYONLY)
endforeach()

# Debian's python3 searches /usr/lib/python3/dist-packages and, for /usr/local,
# /usr/local/lib/python3.X/dist-packages.
if(CMAKE_INSTALL_PREFIX STREQUAL "/usr")
  set(default_python_dir "lib/python3/dist-packages")
else()
  set(default_python_dir
      "lib/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/dist-packages")
endif()
set(FEATUREBOOSTER_PYTHON_INSTALL_DIR "${default_python_dir}" CACHE STRING
    "Where the Python package is installed, relative to CMAKE_INSTALL_PREFIX")
install(TARGETS featurebooster_python LIBRARY DESTINATION
        "${FEATUREBOOSTER_PYTHON_INSTALL_DIR}/featurebooster")
list(TRANSFORM package_files PREPEND "featurebooster/")
install(FILES ${package_files} DESTINATION "${FEATUREBOOSTER_PYTHON_INSTALL_DIR}/featurebooster")

set(FEATUREBOOSTER_PYTHON_PACKAGE_DIR "${CMAKE_CURRENT_BINARY_DIR}" PARENT_SCOPE)
