# Files, images and formats: OpenCV, OpenEXR, yaml-cpp.
umbra_library(umbra_io
  SRCS atomic_file.cc hash.cc mesh_io_internal.cc mesh_io.cc obj_io.cc ply_io.cc bunny_js.cc scene_file.cc strict_yaml.cc config_error.cc model_images.cc image_io.cc exr_io.cc assets.cc
       model_file.cc recording.cc calibration_internal.cc chessboard.cc calibration.cc alignment.cc scene_edit.cc bounded_read.cc image_header.cc matrix_cache.cc huge_pages.cc
  DEPS umbra_estimator opencv_core opencv_imgproc opencv_imgcodecs opencv_calib3d opencv_videoio
       OpenEXR::OpenEXR yaml-cpp)
