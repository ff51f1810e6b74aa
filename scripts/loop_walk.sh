# Sourced by the benchmark scripts (bench_replay.sh, bench_cameras.sh,
# bench_scaling.sh):
#   loop_walk N
# makes out/bench/walkN/ once: recordings/demo/walk (175 frames, 256 x 256
# sRGB PNG) looped to N frames by links, with its recording.yaml (25 fps),
# and sets LOOPED to that directory. Needs ROOT (the checkout).
loop_walk() {
  local n=$1
  LOOPED="out/bench/walk$n"
  [[ -f "$LOOPED/recording.yaml" ]] && return 0
  mkdir -p "$LOOPED"
  for ((i = 0; i < n; i++)); do
    ln -sf "$ROOT/recordings/demo/walk/$(printf 'frame_%05d.png' $((i % 175)))" "$LOOPED/$(printf 'frame_%06d.png' "$i")"
  done
  cat > "$LOOPED/recording.yaml" <<YAML
# recordings/demo/walk looped to $n frames (scripts/loop_walk.sh)
fps: 25
start_time: "2026-06-01T12:00:00Z"
frames: {pattern: "frame_%06d.png", count: $n}
encoding: srgb
bit_depth: 8
YAML
}
