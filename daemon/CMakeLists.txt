umbra_library(umbra_app SRCS cli_common.cc commands.cc DEPS umbra_io CLI11::CLI11)
umbra_executable(umbra SRCS umbra_main.cc DEPS umbra_app)
target_sources(umbra_app PRIVATE sequence.cc render_frame.cc)
