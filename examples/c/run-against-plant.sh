#!/usr/bin/env bash
# Builds the C example and runs it against `pkm plant serve --scenario paper-s1` on loopback:
# the plant in the background, the C controller for SECONDS at RATE Hz. Not part of `cargo
# test` (it needs the machine's real time); exit code 0 when the run completed.
#   examples/c/run-against-plant.sh [SECONDS] [RATE]
set -euo pipefail
cd "$(dirname "$0")/../.."
SECONDS_RUN="${1:-5}"
RATE="${2:-10000}"
PORT="${PKM_EXAMPLE_PORT:-5599}"
cargo build --release -q -p pkm-ffi -p pkm-cli
make -s -C examples/c
target/release/pkm plant serve --scenario paper-s1 --bind "127.0.0.1:$PORT" --once \
    --max-run "$((SECONDS_RUN + 10))" --no-rt --json > target/example-plant.json &
plant=$!
trap 'kill "$plant" 2>/dev/null || true' EXIT
sleep 0.5
examples/c/pkm_controller 127.0.0.1 "$PORT" "$SECONDS_RUN" "$RATE"
wait "$plant" || true
echo "plant counters: $(cat target/example-plant.json)"
