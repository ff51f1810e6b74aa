# Sourced by the evaluation scripts (scripts/eval_detector.sh,
# scripts/eval_near_field.sh): ROOT (the checkout, also the working
# directory), U (the umbra binary, $UMBRA or build/cli/umbra), OUT
# (out/eval/replay), and
#   replay_into NAME MODEL_OR_CONFIG RECORDING
# which replays RECORDING into $OUT/NAME (its log in $OUT/NAME.log) and
# returns 1, after a line saying why, when the recording is missing or the
# replay failed.
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
U="${UMBRA:-build/cli/umbra}"
OUT=out/eval/replay
mkdir -p "$OUT"
replay_into() {
  local name=$1 what=$2 rec=$3
  if [[ ! -f "$rec/recording.yaml" ]]; then
    echo "$name: $rec missing (bash scripts/make_eval_recordings.sh)"
    return 1
  fi
  rm -rf "${OUT:?}/$name"
  "$U" replay "$what" "$rec" --out "$OUT/$name" > "$OUT/$name.log" 2>&1 || {
    echo "$name: replay failed, see $OUT/$name.log"
    return 1
  }
}
