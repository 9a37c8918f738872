#!/usr/bin/env bash
# The C example's exit codes, checked (`.ci/run` runs this): a normal run exits 0, a run whose
# plant goes away exits 1 with the reason, never 0.
#   1. lockstep against `pkm plant serve --lockstep`: no clock, so it completes on any machine,
#      however loaded: exit 0, every cycle run;
#   2. lockstep, the plant killed mid-run: the next answer does not come: exit 1;
#   3. real time, the plant killed mid-run: no fresh measurement within the watchdog: exit 1
#      (on a loaded machine the plant may brake first: exit 1 as well).
# Uses the debug build (`cargo build -p pkm-ffi -p pkm-cli`; PROFILE=release for the other).
#   examples/c/check-exit-codes.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
PROFILE="${PROFILE:-debug}"
PORT="${PKM_EXAMPLE_PORT:-5611}"
if [ "$PROFILE" = release ]; then
  cargo build --release -q -p pkm-ffi -p pkm-cli
else
  cargo build -q -p pkm-ffi -p pkm-cli
fi
make -s -B -C examples/c PROFILE="$PROFILE"
pkm="target/$PROFILE/pkm"
ctrl=examples/c/pkm_controller
log="$(mktemp -d)"
plant=""
trap '[ -n "$plant" ] && kill "$plant" 2>/dev/null; rm -rf "$log"' EXIT

serve() { # serve PORT [options]: the plant in the background, its pid in $plant
  local port="$1"
  shift
  "$pkm" plant serve --scenario paper-s1 --bind "127.0.0.1:$port" --once --max-run 600 --no-rt "$@" \
    > "$log/plant.out" 2> "$log/plant.err" &
  plant=$!
}

fail() {
  echo "error: the C example: $1" >&2
  for f in ctrl.out ctrl.err plant.err; do [ -s "$log/$f" ] && sed "s/^/  $f: /" "$log/$f" >&2; done
  exit 1
}

# 1. a normal lockstep run completes: exit 0
serve "$PORT" --lockstep --rate 10000
status=0
"$ctrl" --lockstep 127.0.0.1 "$PORT" 3 10000 > "$log/ctrl.out" 2> "$log/ctrl.err" || status=$?
wait "$plant" || true
plant=""
[ "$status" -eq 0 ] || fail "a lockstep run exited $status, expected 0"
grep -q "^cycles 30000 of 30000 at 10000 Hz" "$log/ctrl.out" || fail "a lockstep run did not run its 30000 cycles"
echo "C example, lockstep run: exit 0, $(head -1 "$log/ctrl.out")"

# 2. and 3. the plant killed mid-run: exit 1, with the reason
for mode in lockstep realtime; do
  PORT=$((PORT + 1))
  if [ "$mode" = lockstep ]; then
    serve "$PORT" --lockstep --rate 10000
    args=(--lockstep)
  else
    serve "$PORT"
    args=()
  fi
  "$ctrl" "${args[@]}" 127.0.0.1 "$PORT" 60 10000 > "$log/ctrl.out" 2> "$log/ctrl.err" &
  c=$!
  # kill the plant once the run is under way: half a second after the session started
  for _ in $(seq 600); do
    grep -q "session started" "$log/ctrl.err" 2>/dev/null && break
    sleep 0.1
  done
  sleep 0.5
  kill -9 "$plant" 2>/dev/null || true
  wait "$plant" 2>/dev/null || true
  plant=""
  status=0
  wait "$c" || status=$?
  [ "$status" -eq 1 ] || fail "$mode, plant killed: exit $status, expected 1"
  grep -q "stopping" "$log/ctrl.err" || fail "$mode, plant killed: no reason given"
  echo "C example, $mode run with the plant killed: exit 1, $(grep -m1 stopping "$log/ctrl.err")"
done
