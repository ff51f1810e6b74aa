add_library(umbra_test_support STATIC support/test_support.cc)
target_include_directories(umbra_test_support PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(umbra_test_support PUBLIC GTest::gtest)

# The demo model, built once per ctest run and read by the integration tests
# that replay the demo recordings (umbra_test ... DEMO_MODEL): one build instead
# of one per test program (each took 79 s under the sanitizers). --force: a
# model left by an older build of the transport must not be read as current.
set(UMBRA_TEST_DEMO_MODEL ${CMAKE_CURRENT_BINARY_DIR}/demo_model/demo.model)
file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/demo_model)
# UMBRA_TEST_DEMO_MODEL_FROM (scripts/test.sh, for the GCC sanitizer tree): copy
# that model, which the normal build's run has just built from the same
# sources, instead of building it again under ASan (179 s on the critical
# path of that tree's run). Byte-equal, it also keys the daemon's noise
# cache (daemon/pipeline/filter.cc) the same, so the instrumented daemons
# read the propagations the normal run formed. cli_test still builds
# models under ASan.
set(UMBRA_TEST_DEMO_MODEL_FROM "" CACHE FILEPATH "A demo model to copy for the demo_model fixture instead of building it")
if(UMBRA_TEST_DEMO_MODEL_FROM)
  add_test(NAME demo_model COMMAND ${CMAKE_COMMAND} -E copy ${UMBRA_TEST_DEMO_MODEL_FROM} ${UMBRA_TEST_DEMO_MODEL})
else()
  add_test(NAME demo_model COMMAND umbra build ${PROJECT_SOURCE_DIR}/scenes/demo/scene.yaml
    -o ${UMBRA_TEST_DEMO_MODEL} --force -q)
endif()
math(EXPR demo_model_timeout "600 * ${UMBRA_TEST_TIMEOUT_FACTOR}")
# UMBRA_TEST_TARGET: what scripts/sanitize.sh builds for it before umbra exists (its name is not a target).
set_tests_properties(demo_model PROPERTIES FIXTURES_SETUP demo_model LABELS integration TIMEOUT ${demo_model_timeout}
  ENVIRONMENT "UMBRA_TEST_TARGET=umbra")

umbra_test(conventions_test SRCS estimator/conventions_test.cc DEPS umbra_estimator)
umbra_test(isa_check_test SRCS estimator/isa_check_test.cc DEPS umbra_isa_check)
umbra_test(scene_test SRCS estimator/scene_test.cc DEPS umbra_estimator)
umbra_test(transport_test SRCS estimator/transport_test.cc DEPS umbra_estimator)
umbra_test(regularizer_test SRCS estimator/regularizer_test.cc DEPS umbra_estimator)
umbra_test(model_test SRCS estimator/model_test.cc DEPS umbra_estimator)
umbra_test(model_solve_test SRCS estimator/model_solve_test.cc DEPS umbra_estimator)
umbra_test(batched_product_test SRCS estimator/batched_product_test.cc DEPS umbra_estimator)
umbra_test(model_nonnegative_test SRCS estimator/model_nonnegative_test.cc DEPS umbra_estimator)
umbra_test(fixed16_test SRCS estimator/fixed16_test.cc DEPS umbra_estimator)
umbra_test(bf16_matrix_test SRCS estimator/bf16_matrix_test.cc DEPS umbra_estimator)
umbra_test(environment_test SRCS estimator/environment_test.cc DEPS umbra_estimator)
umbra_test(path_tracer_test SRCS estimator/path_tracer_test.cc DEPS umbra_estimator opencv_calib3d)
umbra_test(sensor_test SRCS estimator/sensor_test.cc DEPS umbra_estimator)
umbra_test(stability_test SRCS estimator/stability_test.cc DEPS umbra_estimator)
umbra_test(near_field_test SRCS estimator/near_field_test.cc DEPS umbra_estimator)
umbra_test(mesh_io_test SRCS io/mesh_io_test.cc DEPS umbra_io)
umbra_test(scene_file_test SRCS io/scene_file_test.cc DEPS umbra_io)
umbra_test(image_io_test SRCS io/image_io_test.cc DEPS umbra_io)
umbra_test(exr_io_test SRCS io/exr_io_test.cc DEPS umbra_io)
umbra_test(assets_test SRCS io/assets_test.cc DEPS umbra_io)
umbra_test(model_file_test SRCS io/model_file_test.cc DEPS umbra_io)
umbra_test(atomic_file_test SRCS io/atomic_file_test.cc DEPS umbra_io)
umbra_test(matrix_cache_test SRCS io/matrix_cache_test.cc DEPS umbra_io)
umbra_test(cli_test SRCS cli/cli_test.cc DEPS umbra_cli GTest::gmock LABEL integration TIMEOUT 1200)
umbra_test(render_cli_test SRCS cli/render_cli_test.cc DEPS umbra_cli GTest::gmock LABEL integration)
umbra_test(recording_test SRCS io/recording_test.cc DEPS umbra_io)
umbra_test(sequence_test SRCS cli/sequence_test.cc DEPS umbra_cli GTest::gmock LABEL integration)
umbra_test(v4l2_capture_test SRCS daemon/v4l2_capture_test.cc daemon/emulated_v4l2.cc daemon/emulated_v4l2_ioctl.cc DEPS umbra_v4l2)
umbra_test(v4l2_hardware_test SRCS daemon/v4l2_hardware_test.cc DEPS umbra_v4l2 LABEL hardware)
# No /dev/video* here: ctest reports the test as skipped, not passed.
set_tests_properties(v4l2_hardware_test PROPERTIES SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")
umbra_test(detector_test SRCS estimator/detector_test.cc DEPS umbra_estimator)
umbra_test(pixel_noise_test SRCS estimator/pixel_noise_test.cc DEPS umbra_estimator)
umbra_test(robust_test SRCS estimator/robust_test.cc DEPS umbra_estimator)
umbra_test(null_calibration_test SRCS estimator/null_calibration_test.cc DEPS umbra_estimator)
umbra_test(residual_test_test SRCS estimator/residual_test_test.cc DEPS umbra_estimator)
umbra_test(noise_robust_detection_test SRCS estimator/noise_robust_detection_test.cc DEPS umbra_estimator)
umbra_test(event_json_test SRCS daemon/event_json_test.cc DEPS umbra_outputs)
umbra_test(event_log_test SRCS daemon/event_log_test.cc DEPS umbra_outputs)
umbra_test(map_store_test SRCS daemon/map_store_test.cc DEPS umbra_outputs)
umbra_test(hooks_test SRCS daemon/hooks_test.cc DEPS umbra_outputs)
umbra_test(status_test SRCS daemon/status_test.cc DEPS umbra_outputs)
umbra_test(config_test SRCS daemon/config_test.cc DEPS umbra_config)
umbra_test(camera_moved_test SRCS daemon/camera_moved_test.cc DEPS umbra_daemon)
umbra_test(pipeline_stages_test SRCS daemon/pipeline_stages_test.cc DEPS umbra_daemon)
umbra_test(pipeline_calibration_test SRCS daemon/pipeline_calibration_test.cc DEPS umbra_daemon)
umbra_test(residual_stage_test SRCS daemon/residual_stage_test.cc DEPS umbra_daemon)
umbra_test(umbrad_test SRCS daemon/umbrad_test.cc DEPS umbra_cli LABEL integration TIMEOUT 900 DEMO_MODEL)
add_dependencies(umbrad_test umbrad)
# Monitoring: each starts the real service (mosquitto / umbrad with /metrics) on a free loopback port.
umbra_test(mqtt_test SRCS daemon/mqtt_test.cc DEPS umbra_cli umbra_monitoring LABEL integration TIMEOUT 900 DEMO_MODEL)
add_dependencies(mqtt_test umbrad)
umbra_test(metrics_test SRCS daemon/metrics_test.cc DEPS umbra_cli umbra_monitoring LABEL integration TIMEOUT 600 DEMO_MODEL)
add_dependencies(metrics_test umbrad)
# The web view and IP cameras (docs/WEB.md): umbrad with http:, headless Chromium; a local MJPEG server.
umbra_test(web_test SRCS daemon/web_test.cc DEPS umbra_cli umbra_monitoring LABEL integration TIMEOUT 300 DEMO_MODEL)
add_dependencies(web_test umbrad)
umbra_test(ip_source_test SRCS daemon/ip_source_test.cc DEPS umbra_cli umbra_daemon LABEL integration TIMEOUT 300 DEMO_MODEL)
add_dependencies(ip_source_test umbrad)
umbra_test(systemd_unit_test SRCS daemon/systemd_unit_test.cc DEPS umbra_test_support)
target_compile_definitions(systemd_unit_test PRIVATE UMBRA_INSTALL_PREFIX="${CMAKE_INSTALL_PREFIX}")
umbra_test(solvers_test SRCS estimator/solvers_test.cc DEPS umbra_estimator)
umbra_test(calibration_test SRCS io/calibration_test.cc DEPS umbra_io)
umbra_test(chessboard_test SRCS io/chessboard_test.cc DEPS umbra_io)
umbra_test(alignment_test SRCS io/alignment_test.cc DEPS umbra_io)
# Both path-trace 384 x 384 frames: minutes under ASan at -O1. The label puts
# them in CI's GCC sanitizer tree with the integration tests (scripts/test.sh).
set_property(TEST calibration_test alignment_test APPEND PROPERTY LABELS slow)
umbra_test(scene_edit_test SRCS io/scene_edit_test.cc DEPS umbra_io)
umbra_test(nelder_mead_test SRCS estimator/nelder_mead_test.cc DEPS umbra_estimator)
umbra_test(pose_fit_test SRCS estimator/pose_fit_test.cc DEPS umbra_estimator)
umbra_test(setup_cli_test SRCS cli/setup_cli_test.cc DEPS umbra_cli GTest::gmock LABEL integration)
umbra_test(umbrad_v4l2_test SRCS daemon/umbrad_v4l2_test.cc daemon/emulated_v4l2.cc daemon/emulated_v4l2_ioctl.cc DEPS umbra_cli LABEL integration DEMO_MODEL)

# The include rule: each probe is compiled with the usage requirements of one
# layer's library and includes a header of the layer above (never built by `all`).
add_library(include_probe_estimator OBJECT EXCLUDE_FROM_ALL build/wrong_way_estimator.cc)
target_link_libraries(include_probe_estimator PRIVATE umbra_estimator)
add_library(include_probe_io OBJECT EXCLUDE_FROM_ALL build/wrong_way_io.cc)
target_link_libraries(include_probe_io PRIVATE umbra_io)
add_library(include_probe_daemon OBJECT EXCLUDE_FROM_ALL build/wrong_way_daemon.cc)
target_link_libraries(include_probe_daemon PRIVATE umbra_daemon)
add_library(include_probe_allowed OBJECT EXCLUDE_FROM_ALL build/right_way_daemon.cc)
target_link_libraries(include_probe_allowed PRIVATE umbra_daemon)
add_test(NAME include_rule_test
         COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/build/include_rule_test.cmake)
# It runs the build tool in the build directory: never next to another test doing the same.
set_tests_properties(include_rule_test PROPERTIES LABELS unit RESOURCE_LOCK build_directory)
umbra_test(report_test SRCS cli/report/report_test.cc DEPS umbra_cli GTest::gmock LABEL integration)
umbra_test(report_spec_test SRCS cli/report/spec_test.cc DEPS umbra_cli GTest::gmock)
umbra_test(albedo_test SRCS estimator/albedo_test.cc DEPS umbra_estimator)
umbra_test(albedo_cli_test SRCS cli/albedo_cli_test.cc DEPS umbra_cli GTest::gmock LABEL integration)
# umbrad's albedo refresh on a looped recording of three skies (daemon/pipeline/albedo_refresh.h).
umbra_test(albedo_refresh_test SRCS daemon/albedo_refresh_test.cc DEPS umbra_cli umbra_daemon GTest::gmock
  LABEL integration TIMEOUT 600)
add_dependencies(albedo_refresh_test umbrad umbrad-main)
umbra_test(report_plots_test SRCS cli/report/plots_test.cc DEPS umbra_cli)
umbra_test(report_summary_test SRCS cli/report/summary_test.cc DEPS umbra_cli GTest::gmock)
# The Debian package (cmake/packaging.cmake): checks the .deb that scripts/make_deb.sh
# left in build-deb/ (or $UMBRA_DEB). Label `package`, left out of scripts/test.sh.
find_program(UMBRA_DPKG_DEB dpkg-deb)
if(UMBRA_DPKG_DEB)
  add_test(NAME deb_package_test COMMAND bash ${PROJECT_SOURCE_DIR}/tests/packaging/deb_test.sh ${PROJECT_SOURCE_DIR}/build-deb)
  set_tests_properties(deb_package_test PROPERTIES LABELS package TIMEOUT 120)
endif()

# Tests that make or read their fixtures with OpenCV's own codecs (the
# programs under test load them only through io/cv_plugin.h).
foreach(t scene_file_test image_io_test recording_test v4l2_capture_test umbrad_test ip_source_test calibration_test
          chessboard_test setup_cli_test umbrad_v4l2_test report_test report_plots_test)
  target_link_libraries(${t} PRIVATE opencv_imgcodecs opencv_videoio)
endforeach()
umbra_test(image_codec_test SRCS io/image_codec_test.cc DEPS umbra_io opencv_imgcodecs)
add_dependencies(image_codec_test umbra umbrad-main)
