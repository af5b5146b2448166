# run_trainer(EXPECTED_RC ARGS...): runs ${TRAIN} ${common} ARGS, fails unless it exits with
# EXPECTED_RC (FAILS: any but 0), and leaves its stdout and stderr in `output`.
function(run_trainer expect_rc)
  execute_process(COMMAND ${TRAIN} ${common} ${ARGN}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE out)
  message(STATUS "${out}")
  if((expect_rc STREQUAL "FAILS" AND rc EQUAL 0)
     OR (NOT expect_rc STREQUAL "FAILS" AND NOT rc EQUAL expect_rc))
    message(FATAL_ERROR "trainer exited with ${rc}, expected ${expect_rc}")
  endif()
  set(output "${out}" PARENT_SCOPE)
endfunction()
