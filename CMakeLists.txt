cmake_minimum_required(VERSION 3.25)
project(umbra VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# -march=native: the transport and the per-frame solve are bandwidth/FMA bound
# and this project is built on the machine that runs it.
option(UMBRA_NATIVE "Compile for the building machine's CPU" ON)
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")
# UMBRA_BUILD_ISA: the extensions -march=native turns on that the start-up
# check (estimator/isa_check.h) verifies, as __builtin_cpu_supports names.
set(UMBRA_BUILD_ISA "")
if(UMBRA_NATIVE)
  add_compile_options(-march=native)
  execute_process(COMMAND ${CMAKE_CXX_COMPILER} -march=native -dM -E -x c++ /dev/null
                  OUTPUT_VARIABLE native_macros ERROR_QUIET)
  set(isa_list "")
  foreach(isa avx2 fma avx512f)
    string(TOUPPER ${isa} isa_macro)
    if(native_macros MATCHES "#define __${isa_macro}__ 1")
      list(APPEND isa_list ${isa})
    endif()
  endforeach()
  list(JOIN isa_list "," UMBRA_BUILD_ISA)
  message(STATUS "UMBRA_NATIVE: executables check the CPU for: ${UMBRA_BUILD_ISA}")
endif()
# -Wno-(maybe-)uninitialized: GCC 12 false positives (_mm512_undefined_*) inside Eigen's AVX-512 kernels
# (clang, used by the fuzz build, has no -Wmaybe-uninitialized).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  add_compile_options(-Wall -Wextra -Wno-unused-parameter -Wno-maybe-uninitialized -Wno-uninitialized)
else()
  add_compile_options(-Wall -Wextra -Wno-unused-parameter -Wno-uninitialized)
endif()
# CI builds with -Werror (scripts/setup.sh sets it when CI is set): a new warning fails the run.
option(UMBRA_WERROR "Treat warnings as errors" OFF)
if(UMBRA_WERROR)
  add_compile_options(-Werror)
endif()

option(UMBRA_BUILD_TESTS "Build the test suite" ON)
option(UMBRA_BUILD_BENCHMARKS "Build the Google Benchmark targets" ON)
# Sanitizer builds (scripts/sanitize.sh) run several times slower: every test's timeout is multiplied.
set(UMBRA_TEST_TIMEOUT_FACTOR 1 CACHE STRING "Factor applied to every test's ctest timeout")

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(spdlog REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio calib3d video)
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
find_package(OpenEXR 3 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(CLI11 REQUIRED)

# The include rule, enforced by the build: a library of layer L sees only
# the headers of L and of the layers it links (estimator <- io <- daemon <-
# cli). Each layer's folder is exposed through its own staging directory
# (build/include/L/L -> the source folder), so `#include "io/..."` inside
# estimator/ fails to compile: no include path leads there.
function(umbra_layer_include_dir layer out)
  set(dir ${PROJECT_BINARY_DIR}/include/${layer})
  if(NOT EXISTS ${dir}/${layer})
    file(MAKE_DIRECTORY ${dir})
    file(CREATE_LINK ${PROJECT_SOURCE_DIR}/${layer} ${dir}/${layer} SYMBOLIC)
  endif()
  set(${out} ${dir} PARENT_SCOPE)
endfunction()

# One helper per kind of target. The layer is the folder the library lives in.
function(umbra_library name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_library(${name} STATIC ${ARG_SRCS})
  file(RELATIVE_PATH layer ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR})
  umbra_layer_include_dir(${layer} include_dir)
  target_include_directories(${name} PUBLIC ${include_dir})
  target_link_libraries(${name} PUBLIC ${ARG_DEPS})
endfunction()

# Every executable starts with the ISA check (a constructor in umbra_isa_check).
function(umbra_executable name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SRCS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} umbra_isa_check)
endfunction()

# The start-up ISA check, compiled for baseline x86-64 (the last -march wins)
# so that it runs on the CPU it is about to reject. An object library: its
# constructor is linked in although nothing calls it.
add_library(umbra_isa_check OBJECT estimator/isa_check.cc)
umbra_layer_include_dir(estimator isa_include_dir)
target_include_directories(umbra_isa_check PUBLIC ${isa_include_dir})
target_compile_definitions(umbra_isa_check PRIVATE UMBRA_BUILD_ISA="${UMBRA_BUILD_ISA}")
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  target_compile_options(umbra_isa_check PRIVATE -march=x86-64 -mtune=generic)
endif()

# umbra_test(NAME SRCS ... DEPS ... LABEL unit|integration|hardware [DEMO_MODEL])
# DEMO_MODEL: the test reads the demo model that the demo_model fixture builds
# (tests/CMakeLists.txt) instead of building its own.
function(umbra_test name)
  cmake_parse_arguments(ARG "DEMO_MODEL" "LABEL;TIMEOUT" "SRCS;DEPS" ${ARGN})
  if(NOT ARG_LABEL)
    set(ARG_LABEL unit)
  endif()
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 600)
  endif()
  math(EXPR ARG_TIMEOUT "${ARG_TIMEOUT} * ${UMBRA_TEST_TIMEOUT_FACTOR}")
  add_executable(${name} ${ARG_SRCS})
  # The test programs' own code at -O1 in a release build: the libraries they
  # test keep -O2, and -O1 compiles test files (gtest's macros, Eigen in
  # the checks) about a fifth faster, which CI's cold builds pay for.
  if(CMAKE_BUILD_TYPE STREQUAL "Release")
    target_compile_options(${name} PRIVATE -O1)
  endif()
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} umbra_test_support GTest::gtest GTest::gtest_main)
  add_test(NAME ${name} COMMAND ${name})
  # UMBRA_TEST_TIME_SCALE: the tests scale what they wait for by the same factor (testing::TimeScale()).
  set(env "UMBRA_SOURCE_DIR=${PROJECT_SOURCE_DIR};UMBRA_BINARY_DIR=${PROJECT_BINARY_DIR}"
    "UMBRA_TEST_TIME_SCALE=${UMBRA_TEST_TIMEOUT_FACTOR}")
  if(ARG_DEMO_MODEL)
    list(APPEND env "UMBRA_TEST_DEMO_MODEL=${UMBRA_TEST_DEMO_MODEL}")
    set_tests_properties(${name} PROPERTIES FIXTURES_REQUIRED demo_model)
  endif()
  set_tests_properties(${name} PROPERTIES LABELS ${ARG_LABEL} TIMEOUT ${ARG_TIMEOUT} ENVIRONMENT "${env}")
endfunction()

function(umbra_benchmark name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SRCS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} benchmark::benchmark benchmark::benchmark_main)
endfunction()

add_subdirectory(estimator)
add_subdirectory(io)
add_subdirectory(daemon)
add_subdirectory(cli)

# libFuzzer targets (tests/fuzz/): a clang build of their libraries, scripts/fuzz.sh.
option(UMBRA_BUILD_FUZZERS "Build the libFuzzer targets (clang; scripts/fuzz.sh)" OFF)
if(UMBRA_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()

if(UMBRA_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(UMBRA_BUILD_BENCHMARKS)
  # Benchmarks are never part of the pass/fail run: without Google Benchmark they are left out.
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_subdirectory(benchmarks)
  else()
    message(STATUS "Google Benchmark not found (libbenchmark-dev): benchmarks are not built")
  endif()
endif()

# cmake --install: the binaries, the systemd unit template and an example
# configuration (systemd/README.md).
include(GNUInstallDirs)
set(UMBRAD_BIN ${CMAKE_INSTALL_FULL_BINDIR}/umbrad)
set(UMBRAD_CONFIG_DIR ${CMAKE_INSTALL_FULL_SYSCONFDIR}/umbrad)
set(UMBRAD_DOC_DIR ${CMAKE_INSTALL_FULL_DOCDIR})
configure_file(systemd/umbrad@.service.in ${PROJECT_BINARY_DIR}/systemd/umbrad@.service @ONLY)
install(TARGETS umbra umbrad RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# The daemon proper, which the launcher umbrad runs (daemon/umbrad_launcher.cc): not a command.
install(TARGETS umbrad-main RUNTIME DESTINATION ${CMAKE_INSTALL_LIBEXECDIR}/umbra)
install(FILES ${PROJECT_BINARY_DIR}/systemd/umbrad@.service DESTINATION ${CMAKE_INSTALL_PREFIX}/lib/systemd/system)
# The full path: with the prefix /usr (the package) it is /etc/umbrad, where the unit looks.
install(FILES systemd/umbrad.example.yaml DESTINATION ${UMBRAD_CONFIG_DIR})
install(FILES README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(FILES systemd/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR} RENAME systemd.md)

# cpack -G DEB: the Debian package (scripts/make_deb.sh).
include(cmake/packaging.cmake)
