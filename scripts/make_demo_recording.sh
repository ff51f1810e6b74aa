#!/usr/bin/env bash
# Renders the bundled demo recordings recordings/demo/walk,
# recordings/demo/static and recordings/demo/near_sun with the independent
# path tracer (not the transport matrix): a 256x256 monochrome 8-bit sRGB camera at 25 fps (the
# demo camera's optics at half the pixels) with Poisson shot noise (2500
# photons at full scale: a small sensor at moderate gain) and Gaussian read
# noise (sigma 0.004, about 1 DN), under the Poly Haven "park" HDRI; 64
# samples per pixel and up to 3 interreflection bounces (the model has none:
# an honest mismatch). About 2 s per frame on the 2-core machine (350 frames);
# then recordings/demo/distant (5 frames, 16 bit, 256 spp, about 8 s each).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
U=build/cli/umbra
COMMON=(--env assets/hdri/park.exr --spp 64 --max-bounces 3 --seed 7 --width 256 --bits 8
        --exposure 1.2 --photons-per-unit 2500 --read-noise 0.004 -q)
for name in walk static near_sun; do
  rm -rf "recordings/demo/$name.tmp"
  "$U" render scenes/demo/scene.yaml --sequence "recordings/demo/specs/$name.yaml" \
    -o "recordings/demo/$name.tmp" "${COMMON[@]}"
  rm -rf "recordings/demo/$name"
  mv "recordings/demo/$name.tmp" "recordings/demo/$name"
done
# A distant occluder in 16-bit frames with mild noise: single frame pairs
# for `umbra diff`, with the true differential maps.
rm -rf recordings/demo/distant.tmp
"$U" render scenes/demo/scene.yaml --sequence recordings/demo/specs/distant.yaml -o recordings/demo/distant.tmp \
  --env assets/hdri/park.exr --spp 256 --max-bounces 3 --seed 7 --width 256 --bits 16 \
  --exposure 1.2 --photons-per-unit 20000 --read-noise 0.001 -q
rm -rf recordings/demo/distant
mv recordings/demo/distant.tmp recordings/demo/distant
