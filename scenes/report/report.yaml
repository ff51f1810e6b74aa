# The solver report: `umbra report scenes/report/report.yaml -o out/report`
# after `bash scripts/make_report_frames.sh` has rendered the test set.
# Paths are relative to this file. docs/BENCHMARKS.md shows the latest run.
recording: ../../out/report-frames      # path-traced frames with truth (scripts/make_report_frames.sh)
scene: ../demo/scene.yaml               # the main model: the demo (32x64 env, 128x128 image)
model_cache: ../../out/report-models    # models of the scenes here are built once and reused
hdri: ../../assets/hdri/park.exr        # the recording's HDRI: the absolute truth of the reference frame
reference_frame: 0                      # no occluder on frame 0
# Sensor noise applied to the noise-free linear renders (the demo recordings'
# sensor: 2500 photons at full scale, read noise sigma 0.004).
sensor: {photons_per_unit: 2500, read_noise: 0.004, seed: 1}
solvers:
  - {kind: cholesky}                    # the daemon's default (with the backward-error check)
  - {kind: cholesky_nocheck}
  - {kind: cholesky_double}             # A^T dy in double: the exact reference
  - {kind: cholesky_f32}                # A^T dy in float32 products (the fixed-point copy of A not used)
  - {kind: dense}                       # P in 16-bit fixed point
  - {kind: dense_f32}                   # P in float32
  - {kind: lowrank, ranks: [16, 32, 64, 128, 256, 512]}
  - {kind: cg, iterations: [1, 2, 5, 10, 20, 50, 200], warm_start: true}
  - {kind: cg, iterations: [5, 20, 200], warm_start: false}
  - {kind: gd, iterations: [10, 100, 1000]}
  - {kind: refactor}
timing: {min_samples: 40, seconds_per_solver: 0.6}
batch_sizes: [1, 8, 32, 128, 256]
# Every pair refactors B; compare_solvers reruns the solver comparison at the
# pair with the lowest RMSE against the truth.
lambda_sweep:
  lambda_s: [0, 1.0e-4, 1.0e-3, 1.0e-2, 1.0e-1, 1.0, 10.0, 100.0]
  lambda_r: [1.0e-6, 1.0e-4, 1.0e-2, 1.0]
  compare_solvers: true
absolute: {max_iterations: 5000, tolerance: 1.0e-5}
# Sensor noise sweep (SSIM vs SNR, the supplement's Fig. 7): photons at full
# scale and read noise sigma; the first level is noise-free.
snr_sweep:
  - {photons_per_unit: 0, read_noise: 0}
  - {photons_per_unit: 100000, read_noise: 0.0005}
  - {photons_per_unit: 20000, read_noise: 0.001}
  - {photons_per_unit: 2500, read_noise: 0.004}
  - {photons_per_unit: 500, read_noise: 0.008}
  - {photons_per_unit: 100, read_noise: 0.016}
  - {photons_per_unit: 20, read_noise: 0.03}
resolution_sweep: [scene_env16x32_img64.yaml, scene_env16x32.yaml, scene_img64.yaml, ../demo/scene.yaml]
samples_sweep: [scene_spt4.yaml, scene_spt8.yaml, ../demo/scene.yaml]
# reference_ms: the researcher's per-frame time with single-threaded OpenBLAS
# quoted in the report's brief (6.9 ms for 16384 x 1088), used when the local numpy is
# linked against a slower BLAS.
peer: {python: /usr/bin/python3, script: ../../scripts/peer_solve.py, lstsq_frames: 1, repeats: 5,
       reference_ms: 6.9}
