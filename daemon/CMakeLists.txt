# --- umbrad: the monitoring daemon and its pieces ---
# V4L2 capture: every ioctl/mmap/poll goes through daemon/v4l2_device.h so
# tests can drive it with an emulated device.
umbra_library(umbra_v4l2 SRCS v4l2_device.cc v4l2_capture.cc
  DEPS umbra_io spdlog::spdlog opencv_core opencv_imgproc)
# Logging sinks (journald through libsystemd), event log, map retention, hooks, status snapshot.
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
umbra_library(umbra_outputs SRCS logging.cc outputs_internal.cc event_json.cc event_log.cc map_store.cc hooks.cc status.cc DEPS umbra_io PkgConfig::SYSTEMD)
# The daemon's configuration file.
umbra_library(umbra_config SRCS config.cc DEPS umbra_io umbra_v4l2)

# The per-camera pipeline and the sources, used by `umbrad` and `umbra replay`.
umbra_library(umbra_daemon SRCS source.cc ip_source.cc pipeline.cc
  pipeline/capture.cc pipeline/preprocess.cc pipeline/reference.cc pipeline/camera_moved.cc pipeline/gain.cc
  pipeline/solve.cc pipeline/residual.cc pipeline/filter.cc pipeline/calibrate.cc pipeline/detect.cc pipeline/track.cc pipeline/sink.cc pipeline/standard_sink.cc
  pipeline/albedo_refresh.cc
  DEPS umbra_io umbra_v4l2 umbra_outputs umbra_config PkgConfig::SYSTEMD opencv_video)
# Monitoring (docs/MONITORING.md): MQTT through libmosquitto, Prometheus /metrics through cpp-httplib.
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
# Debian's cpp-httplib is a compiled library (libcpp-httplib.so), not header-only.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_package(Threads REQUIRED)
# The web view's page, script and style sheet, embedded into the binary (daemon/web_assets.h).
file(GLOB UMBRA_WEB_ASSETS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/web_assets/*)
list(SORT UMBRA_WEB_ASSETS)
string(REPLACE ";" "|" UMBRA_WEB_ASSET_ARG "${UMBRA_WEB_ASSETS}")  # one argument for the script
add_custom_command(OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cc
  COMMAND ${CMAKE_COMMAND} -DOUTPUT=${CMAKE_CURRENT_BINARY_DIR}/web_assets.cc "-DFILES=${UMBRA_WEB_ASSET_ARG}"
          -P ${PROJECT_SOURCE_DIR}/cmake/embed_assets.cmake
  DEPENDS ${UMBRA_WEB_ASSETS} ${PROJECT_SOURCE_DIR}/cmake/embed_assets.cmake
  COMMENT "Embedding the web view's assets" VERBATIM)
umbra_library(umbra_monitoring SRCS mqtt.cc metrics.cc http_server.cc web_view.cc ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cc
  pipeline/monitor_sink.cc
  DEPS umbra_daemon PkgConfig::MOSQUITTO PkgConfig::HTTPLIB Threads::Threads)
# The daemon proper, and `umbrad`, a dependency-free launcher that blocks the
# stop signals across the daemon's slow dynamic loading (umbrad_launcher.cc).
umbra_executable(umbrad-main SRCS umbrad_main.cc DEPS umbra_daemon umbra_monitoring CLI11::CLI11)
# Plain libc, statically linked, for baseline x86-64: it must be running,
# with the stop signals blocked, within microseconds of exec.
# Never instrumented: under the sanitizers it loaded their runtimes (and
# libstdc++) before its main, and a SIGTERM 10 ms after exec met the default
# disposition (umbrad_test SigtermRightAfterStartIsACleanStop). It makes
# a few libc calls on fixed-size buffers and nothing else.
add_executable(umbrad umbrad_launcher.cc)
if(CMAKE_BUILD_TYPE MATCHES "^(Asan|Fuzz)$")
  target_compile_options(umbrad PRIVATE -fno-sanitize=all)
  target_link_options(umbrad PRIVATE -fno-sanitize=all)
endif()
target_link_options(umbrad PRIVATE -static)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  target_compile_options(umbrad PRIVATE -march=x86-64 -mtune=generic)
endif()
add_dependencies(umbrad umbrad-main)
# Where `cmake --install` puts umbrad-main (CMakeLists.txt), relative to where it puts umbrad.
include(GNUInstallDirs)
file(RELATIVE_PATH UMBRAD_MAIN_DIR ${CMAKE_INSTALL_FULL_BINDIR} ${CMAKE_INSTALL_FULL_LIBEXECDIR}/umbra)
target_compile_definitions(umbrad PRIVATE UMBRAD_MAIN_DIR="${UMBRAD_MAIN_DIR}")
