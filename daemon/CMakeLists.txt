umbra_library(umbra_app SRCS commands.cc sequence.cc render_frame.cc report.cc setup_commands.cc
  DEPS umbra_daemon CLI11::CLI11)
umbra_executable(umbra SRCS umbra_main.cc DEPS umbra_app)

# --- umbrad: the monitoring daemon and its pieces ---
# V4L2 capture: every ioctl/mmap/poll goes through daemon/v4l2_device.h so
# tests can drive it with an emulated device.
umbra_library(umbra_v4l2 SRCS v4l2_device.cc v4l2_capture.cc
  DEPS spdlog::spdlog opencv_core opencv_imgproc opencv_imgcodecs)
# Event log, map retention, hooks, status snapshot.
umbra_library(umbra_outputs SRCS outputs.cc DEPS umbra_io)
# The daemon's configuration file.
umbra_library(umbra_config SRCS config.cc DEPS umbra_io)

# The daemon's pipeline and the shared CLI plumbing, used by `umbrad` and `umbra replay`.
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
umbra_library(umbra_daemon SRCS cli_common.cc source.cc pipeline.cc replay.cc
  DEPS umbra_io umbra_v4l2 umbra_outputs umbra_config PkgConfig::SYSTEMD)
umbra_executable(umbrad SRCS umbrad_main.cc DEPS umbra_daemon CLI11::CLI11)
