# Files, images and formats: OpenCV, OpenEXR, yaml-cpp.
umbra_library(umbra_io
  SRCS atomic_file.cc hash.cc mesh_io.cc scene_file.cc image_io.cc exr_io.cc assets.cc model_file.cc
  DEPS umbra_estimator opencv_core opencv_imgproc opencv_imgcodecs opencv_calib3d
       OpenEXR::OpenEXR yaml-cpp)
target_sources(umbra_io PRIVATE recording.cc)
target_link_libraries(umbra_io PUBLIC opencv_videoio)
target_sources(umbra_io PRIVATE strict_yaml.cc)
