umbra_benchmark(umbra_benchmarks SRCS solve_benchmark.cc transport_benchmark.cc DEPS umbra_estimator)
# umbrad's per-frame latency and replay throughput on the demo model and recording.
umbra_benchmark(daemon_benchmarks SRCS daemon_benchmark.cc DEPS umbra_cli)
target_compile_definitions(daemon_benchmarks PRIVATE UMBRA_SOURCE_DIR_DEFAULT="${PROJECT_SOURCE_DIR}"
                           UMBRA_BINARY_DIR_DEFAULT="${PROJECT_BINARY_DIR}")
# The per-frame cost of the noise-robust detector pieces (per-pixel variance, robust weights, residual test, null calibration).
umbra_benchmark(noise_benchmarks SRCS noise_benchmark.cc DEPS umbra_estimator)
