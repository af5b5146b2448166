# The trainer's rendered scenes end to end on ORB (no colmap needed): scenes painted with
# examples/scene are rendered into WORK/rendered, their pairs train, and a cache made with other
# settings is refused.
file(REMOVE_RECURSE "${WORK_DIR}")
set(common --image_path ${IMAGES} --model_config ORB+Boost-B --batch_size 2 --warmup 1
           --max_num_features 300 --num_threads 1 --seed 5 --multiview_fraction 1 --steps 2
           --validate_every 2)
include(${CMAKE_CURRENT_LIST_DIR}/trainer_test_functions.cmake)

run_trainer(0 --workspace_path ${WORK_DIR}/a --rendered_scenes 2 --rendered_views 3
            --output_path ${WORK_DIR}/a.safetensors)
if(NOT output MATCHES "([0-9]+) rendered training pairs from 2 scenes")
  message(FATAL_ERROR "no rendered training pairs reported")
endif()
if(CMAKE_MATCH_1 LESS 3)
  message(FATAL_ERROR "only ${CMAKE_MATCH_1} of 6 rendered pairs overlap")
endif()
foreach(scene 0000 0001)
  foreach(file images/0002.png depth/0002.tiff gt/0002.png.camera)
    if(NOT EXISTS ${WORK_DIR}/a/rendered/${scene}/${file})
      message(FATAL_ERROR "rendered scene ${scene} lacks ${file}")
    endif()
  endforeach()
endforeach()
if(EXISTS ${WORK_DIR}/a/rendered/0001.part OR NOT EXISTS ${WORK_DIR}/a.safetensors)
  message(FATAL_ERROR "a half-written scene was left, or no model was written")
endif()

# The scenes are reused, not rendered again; other settings are refused.
run_trainer(0 --workspace_path ${WORK_DIR}/a --rendered_scenes 2 --rendered_views 3
            --output_path ${WORK_DIR}/b.safetensors)
if(output MATCHES "rendering scene")
  message(FATAL_ERROR "cached scenes were rendered again")
endif()
run_trainer(1 --workspace_path ${WORK_DIR}/a --rendered_scenes 2 --rendered_views 4
            --output_path ${WORK_DIR}/c.safetensors)
if(NOT output MATCHES "was made with .* this run asks for")
  message(FATAL_ERROR "scenes rendered with other settings were not refused")
endif()
