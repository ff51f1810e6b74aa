#!/usr/bin/env bash
# Regenerates the bundled demo frame pair in recordings/demo/ from the demo
# model: y = A x with the park HDRI (reference), and the same with a dark
# disc on the horizon (an occluder), both with mild Gaussian noise and 16-bit
# sRGB quantisation. These frames are made with umbra's own transport, so
# they demonstrate the pipeline but prove nothing about accuracy (see
# recordings/demo/README.md).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
U=build/cli/umbra
M=out/demo/demo.model
mkdir -p out/demo recordings/demo
$U build scenes/demo/scene.yaml -o $M -q
EXPOSURE=0.5
$U synth $M --env assets/hdri/park.exr --exposure $EXPOSURE --noise 0.001 --seed 1 \
  -o recordings/demo/reference.png --env-output recordings/demo/truth_env.exr
$U synth $M --env assets/hdri/park.exr --exposure $EXPOSURE --noise 0.001 --seed 2 \
  --occluder 120,8,8,0.05 -o recordings/demo/frame.png --diff-output recordings/demo/truth_diff.exr
