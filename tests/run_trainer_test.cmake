# Three short ORB+Boost-B runs: A (8 steps), B (8 steps, same seed), C (stopped at step 4 of 8,
# then resumed).
file(REMOVE_RECURSE "${WORK_DIR}")
set(common --image_path ${IMAGES} --model_config ORB+Boost-B --batch_size 2 --warmup 2
           --pairs_per_image 1 --max_num_features 300 --validate_every 4 --num_threads 1 --seed 5)
function(train name steps)
  execute_process(COMMAND ${TRAIN} ${common} --work_path ${WORK_DIR}/${name} --steps ${steps}
                          --output_path ${WORK_DIR}/${name}.safetensors ${ARGN}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  message(STATUS "${out}")
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "trainer failed (${rc})")
  endif()
endfunction()
train(a 8)
train(b 8)
train(c 8 --stop_at_step 4)
train(c 8 --resume)
foreach(other b c)
  file(SHA256 ${WORK_DIR}/a.safetensors want)
  file(SHA256 ${WORK_DIR}/${other}.safetensors got)
  if(NOT want STREQUAL got)
    message(FATAL_ERROR "run ${other} differs from run a")
  endif()
endforeach()

# --init M.safetensors starts from a trained model: with no steps, it comes out unchanged.
train(d 0 --init ${WORK_DIR}/a.safetensors)
file(SHA256 ${WORK_DIR}/a.safetensors want)
file(SHA256 ${WORK_DIR}/d.safetensors got)
if(NOT want STREQUAL got)
  message(FATAL_ERROR "--init a.safetensors with 0 steps changed the weights")
endif()
execute_process(COMMAND ${TRAIN} ${common} --work_path ${WORK_DIR}/e --steps 1
                        --output_path ${WORK_DIR}/e.safetensors --init bogus
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc EQUAL 0 OR NOT out MATCHES "--init is raw, random or a .safetensors model")
  message(FATAL_ERROR "--init bogus: expected a clear error, got (${rc}) ${out}")
endif()

# A work folder's cached warps belong to their seed: another seed must not reuse them.
list(FIND common --seed at)
math(EXPR value_at "${at} + 1")
set(reseeded ${common})
list(REMOVE_AT reseeded ${at} ${value_at})
execute_process(COMMAND ${TRAIN} ${reseeded} --work_path ${WORK_DIR}/a --steps 1 --seed 6
                        --output_path ${WORK_DIR}/f.safetensors
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc EQUAL 0 OR NOT out MATCHES "was made with .*use another --work_path")
  message(FATAL_ERROR "another seed on a cached work folder: expected a clear error, got (${rc}) ${out}")
endif()

# SIFT adds its COLMAP database to the cache: another feature count must not reuse it.
find_program(COLMAP colmap)
if(COLMAP)
  set(sift --image_path ${IMAGES} --model_config SIFT+Boost-F --pairs_per_image 1 --steps 0
           --num_threads 1 --seed 5 --work_path ${WORK_DIR}/g --output_path ${WORK_DIR}/g.safetensors)
  execute_process(COMMAND ${TRAIN} ${sift} --max_num_features 300
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "SIFT trainer run failed (${rc}) ${out}")
  endif()
  execute_process(COMMAND ${TRAIN} ${sift} --max_num_features 400
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(rc EQUAL 0 OR NOT out MATCHES "sift_max_num_features.:300.*use another --work_path")
    message(FATAL_ERROR "another SIFT feature count: expected a clear error, got (${rc}) ${out}")
  endif()
endif()
