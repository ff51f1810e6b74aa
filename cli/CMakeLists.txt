# --- umbra: the command-line tool (thin commands over the libraries) ---
umbra_library(umbra_cli
  SRCS commands.cc model_commands.cc render_commands.cc replay_commands.cc progress_printer.cc sequence.cc
       render_frame.cc setup_commands.cc replay.cc albedo_commands.cc
       report/spec.cc report/runs.cc report/measurements.cc report/sections.cc report/peer.cc report/plots.cc
       report/figures.cc report/summary.cc report/report.cc
  DEPS umbra_daemon CLI11::CLI11)
umbra_executable(umbra SRCS umbra_main.cc DEPS umbra_cli)
