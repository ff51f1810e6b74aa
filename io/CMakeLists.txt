# Files, images and formats: OpenCV, libpng, libjpeg-turbo, OpenEXR, yaml-cpp.
umbra_library(umbra_io
  SRCS atomic_file.cc hash.cc mesh_io_internal.cc mesh_io.cc obj_io.cc ply_io.cc bunny_js.cc scene_file.cc strict_yaml.cc config_error.cc model_images.cc image_io.cc exr_io.cc assets.cc
       model_file.cc recording.cc calibration_internal.cc chessboard.cc calibration.cc alignment.cc scene_edit.cc bounded_read.cc image_header.cc matrix_cache.cc huge_pages.cc
       image_codec.cc cv_plugin.cc
  DEPS umbra_estimator opencv_core opencv_imgproc opencv_calib3d PNG::PNG JPEG::JPEG ${CMAKE_DL_LIBS}
       OpenEXR::OpenEXR yaml-cpp)

# OpenCV's imgcodecs and videoio in a module loaded on first use
# (io/cv_plugin.h): PNM, BMP, TIFF and video. Linked into a program they
# would load ~230 shared libraries at every start.
add_library(umbra_cv_codecs MODULE cv_plugin_module.cc)
umbra_layer_include_dir(io cv_codecs_include_dir)
target_include_directories(umbra_cv_codecs PRIVATE ${cv_codecs_include_dir})
target_link_libraries(umbra_cv_codecs PRIVATE opencv_core opencv_imgcodecs opencv_videoio)
set_target_properties(umbra_cv_codecs PROPERTIES CXX_VISIBILITY_PRESET hidden)
add_dependencies(umbra_io umbra_cv_codecs)
include(GNUInstallDirs)
set(UMBRA_CV_PLUGIN_INSTALL_DIR ${CMAKE_INSTALL_LIBDIR}/umbra)
set_source_files_properties(cv_plugin.cc PROPERTIES COMPILE_DEFINITIONS
  "UMBRA_CV_PLUGIN_BUILD_PATH=\"$<TARGET_FILE:umbra_cv_codecs>\";UMBRA_BUILD_DIR=\"${PROJECT_BINARY_DIR}\";UMBRA_CV_PLUGIN_INSTALL_PATH=\"${CMAKE_INSTALL_PREFIX}/${UMBRA_CV_PLUGIN_INSTALL_DIR}/$<TARGET_FILE_NAME:umbra_cv_codecs>\"")
install(TARGETS umbra_cv_codecs LIBRARY DESTINATION ${UMBRA_CV_PLUGIN_INSTALL_DIR})
