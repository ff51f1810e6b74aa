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
if(UMBRA_NATIVE)
  add_compile_options(-march=native)
endif()
# -Wno-(maybe-)uninitialized: GCC 12 false positives (_mm512_undefined_*) inside Eigen's AVX-512 kernels.
add_compile_options(-Wall -Wextra -Wno-unused-parameter -Wno-maybe-uninitialized -Wno-uninitialized)
# CI builds with -Werror (scripts/setup.sh sets it when CI is set): a new warning fails the run.
option(UMBRA_WERROR "Treat warnings as errors" OFF)
if(UMBRA_WERROR)
  add_compile_options(-Werror)
endif()

option(UMBRA_BUILD_TESTS "Build the test suite" ON)
option(UMBRA_BUILD_BENCHMARKS "Build the Google Benchmark targets" ON)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(spdlog REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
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

function(umbra_executable name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SRCS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS})
endfunction()

# umbra_test(NAME SRCS ... DEPS ... LABEL unit|integration|hardware)
function(umbra_test name)
  cmake_parse_arguments(ARG "" "LABEL;TIMEOUT" "SRCS;DEPS" ${ARGN})
  if(NOT ARG_LABEL)
    set(ARG_LABEL unit)
  endif()
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 600)
  endif()
  add_executable(${name} ${ARG_SRCS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} umbra_test_support GTest::gtest GTest::gtest_main)
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES LABELS ${ARG_LABEL} TIMEOUT ${ARG_TIMEOUT}
    ENVIRONMENT "UMBRA_SOURCE_DIR=${PROJECT_SOURCE_DIR};UMBRA_BINARY_DIR=${PROJECT_BINARY_DIR}")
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
install(FILES ${PROJECT_BINARY_DIR}/systemd/umbrad@.service DESTINATION ${CMAKE_INSTALL_PREFIX}/lib/systemd/system)
# The full path: with the prefix /usr (the package) it is /etc/umbrad, where the unit looks.
install(FILES systemd/umbrad.example.yaml DESTINATION ${UMBRAD_CONFIG_DIR})
install(FILES README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(FILES systemd/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR} RENAME systemd.md)

# cpack -G DEB: the Debian package (scripts/make_deb.sh).
include(cmake/packaging.cmake)
