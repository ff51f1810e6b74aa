# scripts/bench_replay.sh: the demo camera for replay throughput - umbrad's
# defaults, the demo model, no map files (what is timed is decode, solve,
# detection and the event log; `umbra replay` replaces the source).
state_dir: ../../out/bench/state
defaults:
  scene: ../demo/scene.yaml
  model: ../../out/demo/demo.model
  maps: {write: none}
cameras:
  - name: bench
    source: ../../recordings/demo/walk
