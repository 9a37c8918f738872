#!/usr/bin/env bash
# The simulator's speed figure of docs/performance.md: the run loop of a 100 s paper-s1 run
# with adaptive TSM (10^6 closed-loop steps, every effect on, CSV series and plots written),
# best of N (default 3), with the load average before and after (the figure only means
# something on a quiet machine: compare with the load).
#
#   scripts/sim-speed.sh [N] [CONTROLLER]
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-3}
# the label, not the law name: paper-s1 has three adaptive-tsm rows (the ablation), which would
# run side by side and share the cores
ctrl=${2:-Adaptive TSM}
cargo build -p pkm-cli --release --quiet
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
best=""
for i in $(seq 1 "$n"); do
  out=$(mktemp -d)
  target/release/pkm simulate paper-s1 --controller "$ctrl" --quiet --out "$out/run" > /dev/null
  t=$(grep -o '"wall_time_s": *[0-9.e-]*' "$out/run/timing.json" | head -1 | sed 's/.*: *//')
  rm -rf "$out"
  echo "run $i: loop ${t} s"
  if [ -z "$best" ] || awk "BEGIN{exit !($t < $best)}"; then best=$t; fi
done
echo "best of $n: ${best} s ($ctrl, 100 s simulated: $(awk "BEGIN{printf \"%.0f\", 100/$best}")× real time)"
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
