add_executable(colmap_boost
  main.cpp
  bench_command.cpp
  boost_image_command.cpp
  convert_command.cpp
  database_commands.cpp
  draw_matches_command.cpp
  eval_hpatches_command.cpp
  eval_multiview_command.cpp
  eval_pairs_command.cpp
  eval_sfm_command.cpp
  export_import_commands.cpp
  match_command.cpp
  models_command.cpp
  pipeline_command.cpp
  torch_baseline.cpp)
target_compile_definitions(colmap_boost PRIVATE FEATUREBOOSTER_VERSION="${PROJECT_VERSION}")
target_link_libraries(colmap_boost PRIVATE featurebooster featurebooster_app_common opencv_imgcodecs opencv_imgproc
                      CLI11::CLI11 featurebooster_warnings ${CMAKE_DL_LIBS})

# bench --backend libtorch: a module colmap_boost loads only for that backend.
set(torch_module_build "")
set(torch_module_installed "")
if(TARGET featurebooster_torch)
  add_library(featurebooster_libtorch_baseline MODULE torch_baseline_module.cpp)
  target_link_libraries(featurebooster_libtorch_baseline PRIVATE featurebooster_torch)
  set_target_properties(featurebooster_libtorch_baseline PROPERTIES CXX_VISIBILITY_PRESET hidden)
  install(TARGETS featurebooster_libtorch_baseline LIBRARY DESTINATION "${CMAKE_INSTALL_LIBDIR}/featurebooster")
  set(torch_module_build "$<TARGET_FILE:featurebooster_libtorch_baseline>")
  set(torch_module_installed
      "${CMAKE_INSTALL_FULL_LIBDIR}/featurebooster/$<TARGET_FILE_NAME:featurebooster_libtorch_baseline>")
  add_dependencies(colmap_boost featurebooster_libtorch_baseline)
endif()
set_source_files_properties(torch_baseline.cpp PROPERTIES COMPILE_DEFINITIONS
  "FEATUREBOOSTER_TORCH_MODULE_BUILD=\"${torch_module_build}\";FEATUREBOOSTER_TORCH_MODULE_INSTALLED=\"${torch_module_installed}\"")
install(TARGETS colmap_boost RUNTIME DESTINATION "${CMAKE_INSTALL_BINDIR}")
