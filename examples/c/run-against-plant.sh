#!/usr/bin/env bash
# Builds the C example and runs it against `pkm plant serve --scenario paper-s1` on loopback:
# the plant in the background, the C controller for SECONDS at RATE Hz, in real time (needs
# this machine's real time: under load the plant may brake, and the run then fails) or in
# lockstep (no clock: the same result on any machine). Not part of `cargo test`.
# Exit code: the controller's — 0 when the run completed on fresh measurements, 1 when it
# stopped (the plant braked or failed, the link was lost), 2 for bad arguments.
#   examples/c/run-against-plant.sh [SECONDS] [RATE] [realtime|lockstep]
set -euo pipefail
cd "$(dirname "$0")/../.."
SECONDS_RUN="${1:-5}"
RATE="${2:-10000}"
MODE="${3:-realtime}"
PORT="${PKM_EXAMPLE_PORT:-5599}"
case "$MODE" in
  realtime) plant_mode=(); ctrl_mode=() ;;
  lockstep) plant_mode=(--lockstep --rate "$RATE"); ctrl_mode=(--lockstep) ;;
  *) echo "usage: $0 [SECONDS] [RATE] [realtime|lockstep]" >&2; exit 2 ;;
esac
cargo build --release -q -p pkm-ffi -p pkm-cli
make -s -C examples/c
target/release/pkm plant serve --scenario paper-s1 --bind "127.0.0.1:$PORT" --once "${plant_mode[@]}" \
    --max-run "$((SECONDS_RUN + 10))" --no-rt --json > target/example-plant.json &
plant=$!
trap 'kill "$plant" 2>/dev/null || true' EXIT
status=0
examples/c/pkm_controller "${ctrl_mode[@]}" 127.0.0.1 "$PORT" "$SECONDS_RUN" "$RATE" || status=$?
wait "$plant" || true
echo "plant counters: $(cat target/example-plant.json)"
exit "$status"
