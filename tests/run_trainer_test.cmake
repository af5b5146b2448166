# Three short ORB+Boost-B runs: A (8 steps), B (8 steps, same seed), C (stopped at step 4 of 8,
# then resumed).
file(REMOVE_RECURSE "${WORK_DIR}")
set(common --image_path ${IMAGES} --model_config ORB+Boost-B --batch_size 2 --warmup 2
           --pairs_per_image 1 --max_num_features 300 --validate_every 4 --num_threads 1 --seed 5)
function(train name steps)
  execute_process(COMMAND ${TRAIN} ${common} --workspace_path ${WORK_DIR}/${name} --steps ${steps}
                          --output_path ${WORK_DIR}/${name}.safetensors ${ARGN}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  message(STATUS "${out}")
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "trainer failed (${rc})")
  endif()
  set(trained "${out}" PARENT_SCOPE)
endfunction()
train(a 8)
file(WRITE ${WORK_DIR}/a.log "${trained}")
train(b 8)
train(c 8 --stop_at_step 4)
file(WRITE ${WORK_DIR}/c-first.log "${trained}")
train(c 8 --resume)
file(WRITE ${WORK_DIR}/c-resumed.log "${trained}")
foreach(other b c)
  file(SHA256 ${WORK_DIR}/a.safetensors want)
  file(SHA256 ${WORK_DIR}/${other}.safetensors got)
  if(NOT want STREQUAL got)
    message(FATAL_ERROR "run ${other} differs from run a")
  endif()
endforeach()

# scripts/plot_training_log.py draws the same curve from the resumed run's two logs as from the
# uninterrupted run's one (loss at step 8, validations at 0, 4, 8), and refuses a log of no run.
if(NOT PYTHON)
  message(FATAL_ERROR "no Python 3 interpreter for scripts/plot_training_log.py")
endif()
function(plot name)
  execute_process(COMMAND ${PYTHON} ${PLOT} ${ARGN} --output_path ${WORK_DIR}/${name}.svg
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  set(plotted "${rc}: ${out}" PARENT_SCOPE)
endfunction()
plot(a ${WORK_DIR}/a.log)
if(NOT plotted MATCHES "^0: wrote .*a.svg [(]1 logged steps, 3 validations[)]")
  message(FATAL_ERROR "plot_training_log.py a.log: ${plotted}")
endif()
plot(c ${WORK_DIR}/c-first.log ${WORK_DIR}/c-resumed.log)
file(SHA256 ${WORK_DIR}/a.svg want)
file(SHA256 ${WORK_DIR}/c.svg got)
if(NOT want STREQUAL got)
  message(FATAL_ERROR "the resumed run's curve differs from the uninterrupted run's: ${plotted}")
endif()
file(WRITE ${WORK_DIR}/empty.log "train: validation MMA@3 of the raw descriptors 0.5\n")
plot(empty ${WORK_DIR}/empty.log)
if(NOT plotted MATCHES "^2: plot_training_log: .*empty.log: no 'train: step' lines"
   OR EXISTS ${WORK_DIR}/empty.svg)
  message(FATAL_ERROR "plot_training_log.py on a log without steps: ${plotted}")
endif()

# --init_path M.safetensors starts from a trained model: with no steps, it comes out unchanged.
# So does 0.1.0's spelling (--init M.safetensors, --work_path), with a note for each.
train(d 0 --init_path ${WORK_DIR}/a.safetensors)
file(SHA256 ${WORK_DIR}/a.safetensors want)
file(SHA256 ${WORK_DIR}/d.safetensors got)
if(NOT want STREQUAL got)
  message(FATAL_ERROR "--init_path a.safetensors with 0 steps changed the weights")
endif()
execute_process(COMMAND ${TRAIN} ${common} --work_path ${WORK_DIR}/d-old --steps 0
                        --output_path ${WORK_DIR}/d-old.safetensors --init ${WORK_DIR}/a.safetensors
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
file(SHA256 ${WORK_DIR}/d-old.safetensors got)
if(NOT rc EQUAL 0 OR NOT want STREQUAL got OR NOT out MATCHES "note: --work_path is deprecated"
   OR NOT out MATCHES "note: --init with a model file is deprecated")
  message(FATAL_ERROR "0.1.0's --work_path and --init FILE: (${rc}) ${out}")
endif()
# Distillation runs with a teacher (here the model itself, binary of as many bits), alongside the
# precision and false-match terms, and the teacher and its weight come together or not at all.
train(t 2 --init_path ${WORK_DIR}/a.safetensors --teacher_path ${WORK_DIR}/a.safetensors --distill_weight 1
      --precision_weight 1 --false_match_weight 1)
foreach(half "--teacher_path;${WORK_DIR}/a.safetensors" "--distill_weight;1")
  execute_process(COMMAND ${TRAIN} ${common} --workspace_path ${WORK_DIR}/t --steps 1
                          --output_path ${WORK_DIR}/t.safetensors ${half}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(rc EQUAL 0 OR NOT out MATCHES "--teacher_path and --distill_weight go together")
    message(FATAL_ERROR "${half} alone: expected a clear error, got (${rc}) ${out}")
  endif()
endforeach()
foreach(bad "bogus;--init is raw, sqrt or random"
            "sqrt;a square-root start needs non-negative")
  list(GET bad 0 init)
  list(GET bad 1 expected)
  execute_process(COMMAND ${TRAIN} ${common} --workspace_path ${WORK_DIR}/e --steps 1
                          --output_path ${WORK_DIR}/e.safetensors --init ${init}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(rc EQUAL 0 OR NOT out MATCHES "${expected}")
    message(FATAL_ERROR "--init ${init} (ORB): expected a clear error, got (${rc}) ${out}")
  endif()
endforeach()

# Relaxed signs (--sign_sharpness_start) resume exactly too: the sharpness follows the step. A
# float configuration has no signs to relax and is refused before any data is made.
set(relaxed --init_path ${WORK_DIR}/a.safetensors --sign_sharpness_start 0.5 --sign_sharpness_end 8)
train(g 4 ${relaxed})
if(NOT trained MATCHES "sign sharpness")
  message(FATAL_ERROR "a relaxed-signs run does not log its sharpness")
endif()
train(h 4 ${relaxed} --stop_at_step 2)
train(h 4 ${relaxed} --resume)
file(SHA256 ${WORK_DIR}/g.safetensors want)
file(SHA256 ${WORK_DIR}/h.safetensors got)
file(SHA256 ${WORK_DIR}/a.safetensors start)
if(NOT want STREQUAL got OR want STREQUAL start)
  message(FATAL_ERROR "relaxed signs: the resumed run differs from the whole one, or nothing trained")
endif()
# `common` less one option and its value, for runs that give that option another value.
function(common_without option result)
  list(FIND common ${option} at)
  math(EXPR value_at "${at} + 1")
  set(kept ${common})
  list(REMOVE_AT kept ${at} ${value_at})
  set(${result} ${kept} PARENT_SCOPE)
endfunction()
common_without(--model_config as_float)
execute_process(COMMAND ${TRAIN} ${as_float} --workspace_path ${WORK_DIR}/rf --steps 1
                        --output_path ${WORK_DIR}/rf.safetensors --model_config SIFT+Boost-F
                        --sign_sharpness_start 1
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc EQUAL 0 OR NOT out MATCHES "--sign_sharpness_start needs a binary configuration"
   OR EXISTS ${WORK_DIR}/rf)
  message(FATAL_ERROR "--sign_sharpness_start on a float model: expected a clear error, got (${rc}) ${out}")
endif()

# Switches take nothing, or 0, 1, true, false; 7 is refused before anything runs.
execute_process(COMMAND ${TRAIN} ${common} --workspace_path ${WORK_DIR}/sw --steps 1
                        --output_path ${WORK_DIR}/sw.safetensors --symmetric=7
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc EQUAL 0 OR NOT out MATCHES "--symmetric: 7 not in" OR EXISTS ${WORK_DIR}/sw)
  message(FATAL_ERROR "--symmetric=7: expected a clear error, got (${rc}) ${out}")
endif()

# A work folder's cached warps belong to their seed: another seed must not reuse them.
common_without(--seed reseeded)
execute_process(COMMAND ${TRAIN} ${reseeded} --workspace_path ${WORK_DIR}/a --steps 1 --seed 6
                        --output_path ${WORK_DIR}/f.safetensors
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc EQUAL 0 OR NOT out MATCHES "was made with .*use another --workspace_path")
  message(FATAL_ERROR "another seed on a cached work folder: expected a clear error, got (${rc}) ${out}")
endif()

# Nor other warps: they are recorded with the cache when they are not the defaults.
execute_process(COMMAND ${TRAIN} ${common} --workspace_path ${WORK_DIR}/a --steps 1 --shading 0.5
                        --output_path ${WORK_DIR}/f.safetensors
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc EQUAL 0 OR NOT out MATCHES "this run asks for .*\"shading\":0.5.*use another --workspace_path")
  message(FATAL_ERROR "other warps on a cached work folder: expected a clear error, got (${rc}) ${out}")
endif()

# SIFT adds its COLMAP database to the cache: another feature count must not reuse it.
find_program(COLMAP colmap)
if(COLMAP)
  set(sift --image_path ${IMAGES} --model_config SIFT+Boost-F --pairs_per_image 1 --steps 0
           --num_threads 1 --seed 5 --workspace_path ${WORK_DIR}/g --output_path ${WORK_DIR}/g.safetensors)
  execute_process(COMMAND ${TRAIN} ${sift} --max_num_features 300
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "SIFT trainer run failed (${rc}) ${out}")
  endif()
  execute_process(COMMAND ${TRAIN} ${sift} --max_num_features 400
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  if(rc EQUAL 0 OR NOT out MATCHES "sift_max_num_features.:300.*use another --workspace_path")
    message(FATAL_ERROR "another SIFT feature count: expected a clear error, got (${rc}) ${out}")
  endif()
endif()

# --validation_sequences: the trainer's validation MMA@3 of raw ORB on sequences written by
# --write_sequences is eval_hpatches's (both to 5 decimals), and the boosted one runs.
execute_process(COMMAND ${TRAIN} ${common} --workspace_path ${WORK_DIR}/s --write_sequences_path ${WORK_DIR}/seq
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "--write_sequences failed (${rc}) ${out}")
endif()
# Plus a sequence of two blank images (no ORB features): its pair counts as accuracy 0.
string(REPEAT "128 128 128\n" 4096 grey)
file(WRITE ${WORK_DIR}/seq/v_blank/1.ppm "P3\n64 64\n255\n${grey}")
file(WRITE ${WORK_DIR}/seq/v_blank/2.ppm "P3\n64 64\n255\n${grey}")
file(WRITE ${WORK_DIR}/seq/v_blank/H_1_2 "1 0 0\n0 1 0\n0 0 1\n")
execute_process(COMMAND ${COLMAP_BOOST} eval_hpatches --dataset_path ${WORK_DIR}/seq --method orb
                        --output_path ${WORK_DIR}/seq.json
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "eval_hpatches failed (${rc}) ${out}")
endif()
file(READ ${WORK_DIR}/seq.json report)
string(JSON eval_mma3 GET "${report}" methods orb mma all 2)
train(s 0 --validation_sequences_path ${WORK_DIR}/seq)
if(NOT trained MATCHES "validation MMA@3 of the raw descriptors ([0-9.e-]+)")
  message(FATAL_ERROR "no raw validation MMA@3 in: ${trained}")
endif()
set(train_mma3 ${CMAKE_MATCH_1})
# Both as integers in units of 1e-5 (CMake has no floating point).
function(to_1e5 value out)
  if(NOT value MATCHES "^([01])(\\.([0-9]*))?$")
    message(FATAL_ERROR "unexpected MMA '${value}'")
  endif()
  string(SUBSTRING "${CMAKE_MATCH_3}000000" 0 6 digits)
  math(EXPR scaled "${CMAKE_MATCH_1} * 100000 + (${digits} + 5) / 10")
  set(${out} ${scaled} PARENT_SCOPE)
endfunction()
to_1e5(${eval_mma3} want)
to_1e5(${train_mma3} got)
math(EXPR gap "${want} - ${got}")
if(gap GREATER 1 OR gap LESS -1)
  message(FATAL_ERROR "validation MMA@3 ${train_mma3} but eval_hpatches ${eval_mma3}")
endif()
message(STATUS "validation MMA@3 ${train_mma3}, eval_hpatches ${eval_mma3}")
