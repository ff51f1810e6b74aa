# libFuzzer targets (UMBRA_BUILD_FUZZERS, clang only: scripts/fuzz.sh builds
# them in build-fuzz/ with the whole project compiled under
# -fsanitize=fuzzer-no-link,address,undefined). `umbra_fuzzers` builds them all.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "UMBRA_BUILD_FUZZERS needs clang (libFuzzer): scripts/fuzz.sh configures it")
endif()

add_library(umbra_fuzz_input STATIC fuzz_input.cc)
target_include_directories(umbra_fuzz_input PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(umbra_fuzz_input PUBLIC opencv_core opencv_imgcodecs)

# The sequence spec parser lives in the cli layer: its three files, not the
# whole of umbra_cli (the report, the replay), so that build-fuzz stays small.
add_library(umbra_fuzz_sequence STATIC ${PROJECT_SOURCE_DIR}/cli/sequence.cc
  ${PROJECT_SOURCE_DIR}/cli/render_frame.cc ${PROJECT_SOURCE_DIR}/cli/progress_printer.cc)
umbra_layer_include_dir(cli cli_include_dir)
target_include_directories(umbra_fuzz_sequence PUBLIC ${cli_include_dir})
target_link_libraries(umbra_fuzz_sequence PUBLIC umbra_outputs)

add_custom_target(umbra_fuzzers)
function(umbra_fuzzer name)
  cmake_parse_arguments(ARG "" "" "DEPS" ${ARGN})
  add_executable(fuzz_${name} fuzz_${name}.cc)
  target_link_libraries(fuzz_${name} PRIVATE ${ARG_DEPS} umbra_fuzz_input)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  add_dependencies(umbra_fuzzers fuzz_${name})
endfunction()

umbra_fuzzer(scene DEPS umbra_io)
umbra_fuzzer(config DEPS umbra_config)
umbra_fuzzer(recording DEPS umbra_io)
umbra_fuzzer(sequence DEPS umbra_fuzz_sequence)
umbra_fuzzer(model DEPS umbra_io)
umbra_fuzzer(ply DEPS umbra_io)
umbra_fuzzer(obj DEPS umbra_io)
umbra_fuzzer(frame DEPS umbra_io)
