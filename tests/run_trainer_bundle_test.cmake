# A data bundle (--write_data_bundle_path, --data_bundle_path) holds a run's data: training on it
# gives the same weights and validations as training on the images and scenes that made it, for
# ORB (homography pairs plus castle-P30's real pairs at a fifth of their size) and, where colmap
# is installed, COLMAP SIFT. Bad bundles and options that would make data beside one are refused.
if(NOT EXISTS "${SCENES}/castle-P30/gt/0000.jpg.camera")
  message(STATUS "skipped: ${SCENES} is absent")
  return()
endif()
file(REMOVE_RECURSE "${WORK_DIR}")
file(MAKE_DIRECTORY "${WORK_DIR}")
set(common --batch_size 2 --warmup 1 --num_threads 1 --seed 5 --steps 4 --validate_every 2)
include(${CMAKE_CURRENT_LIST_DIR}/trainer_test_functions.cmake)

# The lines a run prints of its data's validations and of its loss, speed left out.
function(validations_of text out)
  string(REGEX MATCHALL "validation MMA@3[^\n]*|loss [0-9.e-]+" lines "${text}")
  set(${out} "${lines}" PARENT_SCOPE)
endfunction()

# Trains NAME once on DATA options and once on the bundle they write; both must agree.
function(same_run_from_bundle name)
  set(data ${ARGN})
  run_trainer(0 ${data} --workspace_path ${WORK_DIR}/${name}-work
              --write_data_bundle_path ${WORK_DIR}/${name}.fbdata)
  if(NOT output MATCHES "wrote [^\n]*${name}.fbdata [(][0-9.]+ MB[)]"
     OR EXISTS ${WORK_DIR}/${name}.fbdata.tmp)
    message(FATAL_ERROR "no bundle written for ${name}")
  endif()
  run_trainer(0 ${data} --workspace_path ${WORK_DIR}/${name}-work
              --output_path ${WORK_DIR}/${name}-images.safetensors)
  validations_of("${output}" from_images)
  run_trainer(0 --data_bundle_path ${WORK_DIR}/${name}.fbdata --workspace_path ${WORK_DIR}/${name}-b
              --output_path ${WORK_DIR}/${name}-bundle.safetensors ${model})
  validations_of("${output}" from_bundle)
  file(SHA256 ${WORK_DIR}/${name}-images.safetensors want)
  file(SHA256 ${WORK_DIR}/${name}-bundle.safetensors got)
  if(NOT want STREQUAL got OR NOT from_images STREQUAL from_bundle OR from_images STREQUAL "")
    message(FATAL_ERROR "${name}: the run on its bundle differs from the run on its images:\n"
                        "${from_images}\n${from_bundle}")
  endif()
  set(output "${output}" PARENT_SCOPE)
endfunction()

set(model --model_config ORB+Boost-B)
same_run_from_bundle(orb ${model} --image_path ${IMAGES} --max_num_features 500
                     --multiview_path ${SCENES}/castle-P30 --multiview_holdout 8
                     --multiview_scale 0.2 --multiview_fraction 0.5)
if(NOT output MATCHES "train: [0-9]+ homography and [1-9][0-9]* real training pairs; [0-9]+ homography validation pairs, [1-9][0-9]* real")
  message(FATAL_ERROR "the ORB bundle lacks homography or real pairs")
endif()

# Several bundles train together: a second, homography-only ORB bundle at another feature count
# beside the first; the run on both holds the pairs of each, and its validation at the start is
# their pair-weighted mean.
run_trainer(0 ${model} --image_path ${IMAGES} --max_num_features 250 --pairs_per_image 1
            --workspace_path ${WORK_DIR}/orb2-work --write_data_bundle_path ${WORK_DIR}/orb2.fbdata)
foreach(run orb orb2 both)
  set(bundles --data_bundle_path ${WORK_DIR}/${run}.fbdata)
  if(run STREQUAL "both")
    set(bundles --data_bundle_path ${WORK_DIR}/orb.fbdata --data_bundle_path ${WORK_DIR}/orb2.fbdata)
  endif()
  run_trainer(0 ${model} ${bundles} --workspace_path ${WORK_DIR}/${run}-mix
              --output_path ${WORK_DIR}/${run}-mix.safetensors)
  file(WRITE ${WORK_DIR}/${run}-mix.log "${output}")
endforeach()
execute_process(COMMAND ${PYTHON} ${CMAKE_CURRENT_LIST_DIR}/check_bundles_together.py
                        ${WORK_DIR}/orb-mix.log ${WORK_DIR}/orb2-mix.log ${WORK_DIR}/both-mix.log
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "two bundles together: ${out}")
endif()
message(STATUS "${out}")

# Refused: a bundle beside an option that makes data, for another feature, with other labels,
# truncated, corrupt, or a file that is no bundle; none of them writes a model.
set(bad --workspace_path ${WORK_DIR}/bad --output_path ${WORK_DIR}/bad.safetensors)
set(orb_bundle --data_bundle_path ${WORK_DIR}/orb.fbdata)
execute_process(COMMAND head -c 300000 ${WORK_DIR}/orb.fbdata
                OUTPUT_FILE ${WORK_DIR}/truncated.fbdata)
# One byte changed in the middle of the compressed stream: its checksum, if nothing else, fails.
execute_process(COMMAND ${PYTHON} -c "import sys; b = bytearray(open(sys.argv[1], 'rb').read()); \
b[len(b) // 2] ^= 0x55; open(sys.argv[2], 'wb').write(b)" ${WORK_DIR}/orb.fbdata
                ${WORK_DIR}/flipped.fbdata RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "could not write flipped.fbdata")
endif()
foreach(case
    "${orb_bundle};${model};--image_path;${IMAGES}@--image_path excludes --data_bundle_path"
    "${orb_bundle};--model_config;SIFT+Boost-F@holds orb features, but 'SIFT[+]Boost-F' boosts sift"
    "${orb_bundle};${model};--positive_px;2@was labelled with .*positive_px.:3.0.*this run asks for .*positive_px.:2.0"
    "--data_bundle_path;${WORK_DIR}/truncated.fbdata;${model}@truncated.fbdata' is truncated"
    "--data_bundle_path;${WORK_DIR}/flipped.fbdata;${model}@flipped.fbdata' is corrupt"
    "--data_bundle_path;${WORK_DIR}/orb-images.safetensors;${model}@is not a featurebooster_train data bundle")
  string(REPLACE "@" ";" parts "${case}")
  list(POP_BACK parts expected)
  run_trainer(FAILS ${bad} ${parts})
  if(NOT output MATCHES "${expected}" OR EXISTS ${WORK_DIR}/bad.safetensors)
    message(FATAL_ERROR "${parts}: expected '${expected}'")
  endif()
endforeach()

# --device cuda trains where LibTorch has CUDA and a GPU, and is refused clearly elsewhere.
execute_process(COMMAND ${TRAIN} ${common} ${model} ${orb_bundle} --device cuda
                        --workspace_path ${WORK_DIR}/cuda --output_path ${WORK_DIR}/cuda.safetensors
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
if(rc EQUAL 0)
  if(NOT EXISTS ${WORK_DIR}/cuda.safetensors)
    message(FATAL_ERROR "--device cuda wrote no model: ${out}")
  endif()
  message(STATUS "trained on CUDA")
elseif(NOT out MATCHES "--device cuda: this LibTorch has no CUDA or sees no GPU"
       OR EXISTS ${WORK_DIR}/cuda.safetensors)
  message(FATAL_ERROR "--device cuda without a GPU: (${rc}) ${out}")
endif()

find_program(COLMAP colmap)
if(COLMAP)
  set(model --model_config SIFT+Boost-F)
  same_run_from_bundle(sift ${model} --image_path ${IMAGES} --max_num_features 300
                       --pairs_per_image 1)
endif()
