# The include rule (docs/ARCHITECTURE.md): builds one probe per layer that
# includes a header of the layer above it and expects each to fail with
# "No such file"; a probe that includes only allowed headers must build, so
# the test cannot pass because the probes fail for another reason.
# Run by ctest as: cmake -DBUILD_DIR=... -P include_rule_test.cmake
foreach(probe estimator io daemon)
  execute_process(COMMAND ${CMAKE_COMMAND} --build ${BUILD_DIR} --target include_probe_${probe}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(rc EQUAL 0)
    message(FATAL_ERROR "include_probe_${probe} compiled: the ${probe} layer can include a header it must not see")
  endif()
  # GCC: "No such file or directory"; clang (the instrumented build, scripts/sanitize.sh): "file not found".
  if(NOT "${out}${err}" MATCHES "No such file or directory|file not found")
    message(FATAL_ERROR "include_probe_${probe} failed for another reason:\n${out}${err}")
  endif()
  message(STATUS "${probe}: the wrong-way include is refused")
endforeach()
execute_process(COMMAND ${CMAKE_COMMAND} --build ${BUILD_DIR} --target include_probe_allowed
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "include_probe_allowed did not compile:\n${out}${err}")
endif()
message(STATUS "daemon: the allowed includes compile")
