# The trainer's real pairs end to end on ../shared's calibrated scenes at a fifth of their size:
# castle-P30 trains (its last eight images validate), entry-P10 validates a model alone, and a
# cache made at another scale is refused.
if(NOT EXISTS "${SCENES}/castle-P30/gt/0000.jpg.camera")
  message(STATUS "skipped: ${SCENES} is absent")
  return()
endif()
file(REMOVE_RECURSE "${WORK_DIR}")
set(common --image_path ${IMAGES} --model_config ORB+Boost-B --batch_size 2 --warmup 1
           --max_num_features 500 --num_threads 1 --seed 5)
include(${CMAKE_CURRENT_LIST_DIR}/trainer_test_functions.cmake)

run_trainer(0 --workspace_path ${WORK_DIR}/a --multiview_path ${SCENES}/castle-P30 --multiview_holdout 8
            --multiview_scale 0.2 --multiview_fraction 1 --steps 2 --validate_every 2
            --output_path ${WORK_DIR}/a.safetensors)
if(NOT output MATCHES "castle-P30: ([0-9]+) real training pairs; images 0022.jpg to 0029.jpg held out")
  message(FATAL_ERROR "no real training pairs reported")
endif()
if(CMAKE_MATCH_1 LESS 10)
  message(FATAL_ERROR "only ${CMAKE_MATCH_1} real training pairs")
endif()
if(NOT output MATCHES "step 2 validation MMA@3 [0-9.]+; real pairs MMA@3 0\\.[0-9]*[1-9]")
  message(FATAL_ERROR "no real-pair validation, or an accuracy of 0")
endif()
if(NOT EXISTS ${WORK_DIR}/a.safetensors)
  message(FATAL_ERROR "no model written")
endif()

run_trainer(0 --workspace_path ${WORK_DIR}/b --init_path ${WORK_DIR}/a.safetensors --validate_only
            --multiview_scale 0.2 --multiview_validation_path ${SCENES}/entry-P10)
if(NOT output MATCHES "entry-P10: ([1-9][0-9]*) real validation pairs" OR
   NOT output MATCHES "validation MMA@3 at the start [0-9.]+; real pairs MMA@3")
  message(FATAL_ERROR "--validate_only did not validate on entry-P10's pairs")
endif()

run_trainer(1 --workspace_path ${WORK_DIR}/a --multiview_path ${SCENES}/castle-P30 --multiview_holdout 8
            --multiview_fraction 1 --steps 2 --multiview_scale 0.25
            --output_path ${WORK_DIR}/c.safetensors)
if(NOT output MATCHES "was made with .* this run asks for")
  message(FATAL_ERROR "a cache made at another scale was not refused")
endif()
