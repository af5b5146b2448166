# The library in modules, each depending only on those before it: core <- colmap <- eval.
# Private headers shared between modules (file_io.hpp, parallel.hpp) are reached through
# featurebooster_internal, which is never installed.
add_library(featurebooster_internal INTERFACE)
target_include_directories(featurebooster_internal INTERFACE "${CMAKE_CURRENT_SOURCE_DIR}/core")

# featurebooster_add_module(NAME SOURCES...): the library featurebooster_NAME, known to users as
# featurebooster::NAME, installed and exported.
function(featurebooster_add_module name)
  add_library(featurebooster_${name} ${ARGN})
  add_library(featurebooster::${name} ALIAS featurebooster_${name})
  set_target_properties(featurebooster_${name} PROPERTIES EXPORT_NAME ${name}
                        VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
  install(TARGETS featurebooster_${name} EXPORT featureboosterTargets
    LIBRARY DESTINATION "${CMAKE_INSTALL_LIBDIR}"
    ARCHIVE DESTINATION "${CMAKE_INSTALL_LIBDIR}")
endfunction()

add_subdirectory(core)
add_subdirectory(colmap)
add_subdirectory(eval)

# The umbrella: every module.
add_library(featurebooster INTERFACE)
add_library(featurebooster::featurebooster ALIAS featurebooster)
target_link_libraries(featurebooster INTERFACE featurebooster_core featurebooster_colmap
                      featurebooster_eval)
install(TARGETS featurebooster EXPORT featureboosterTargets)
