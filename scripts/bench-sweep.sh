#!/usr/bin/env bash
# The sweep benchmark of docs/performance.md: RUNS runs (default 1000) of paper-s1 with
# adaptive TSM for DURATION s each (default 100), a Monte Carlo over the payload mass so that
# every run is a distinct scenario, on JOBS parallel runs (default: all cores). Prints the wall
# time, the CPU time, the peak memory (resident set), the run loops' total time and
#
#   pool efficiency = Σ run-loop time / (JOBS × wall time)
#
# (how much of the wall time the JOBS workers spent in run loops: preparation, writing and the
# tail of the last runs are the rest). With SPEEDUP_RUNS=n (default 0: skipped) it also runs
# n runs with --jobs 1 and with --jobs JOBS and prints the speedup and the parallel efficiency
# speedup / JOBS, which only mean something on an otherwise idle machine: the load average is
# printed before and after each measurement.
#
#   scripts/bench-sweep.sh                       # the issue's 1000 runs of 100 s
#   RUNS=40 DURATION=20 scripts/bench-sweep.sh   # a quick check
#   RUNS=0 SPEEDUP_RUNS=8 scripts/bench-sweep.sh # only the speedup measurement
set -euo pipefail
cd "$(dirname "$0")/.."

RUNS=${RUNS:-1000}
DURATION=${DURATION:-100}
JOBS=${JOBS:-$(nproc)}
SPEEDUP_RUNS=${SPEEDUP_RUNS:-0}

cargo build -p pkm-cli --release --quiet
pkm=target/release/pkm
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

spec() { # name draws
  cat >"$work/$1.toml" <<EOF
name = "$1"
description = "benchmark: $2 runs of $DURATION s paper-s1 with adaptive TSM"
base = "paper-s1"
controllers = ["Adaptive TSM"]
duration = $DURATION

[monte_carlo]
draws = $2
seed = 1

[[monte_carlo.vary]]
key = "plant.payload.mass"
distribution = "uniform"
low = 0.0
high = 0.5
EOF
}

# measure NAME JOBS: runs the study, prints one line of figures
measure() {
  local name=$1 jobs=$2
  local load_before load_after
  load_before=$(cut -d' ' -f1-3 /proc/loadavg)
  /usr/bin/time -f "%e %U %S %M" -o "$work/$name-$jobs.time" \
    "$pkm" sweep "$work/$name.toml" --quiet --jobs "$jobs" --out "$work/$name-$jobs" 2>"$work/$name-$jobs.err" >/dev/null
  load_after=$(cut -d' ' -f1-3 /proc/loadavg)
  read -r wall user sys rss <"$work/$name-$jobs.time"
  local loops
  loops=$(grep -o '([0-9.]* s of run loops)' "$work/$name-$jobs.err" | grep -o '[0-9.]*' | head -1)
  local runs
  runs=$(($(wc -l <"$work/$name-$jobs/results.csv") - 1))
  awk -v n="$name" -v j="$jobs" -v w="$wall" -v u="$user" -v s="$sys" -v m="$rss" -v l="$loops" -v r="$runs" \
    -v lb="$load_before" -v la="$load_after" 'BEGIN {
      printf "%s: %d runs, --jobs %d: wall %.1f s (%.2f min), CPU %.1f s, peak RSS %.0f MB, run loops %.1f s (%.3f s per run), pool efficiency %.1f %%; load average before %s, after %s\n",
        n, r, j, w, w / 60, u + s, m / 1024, l, l / r, 100 * l / (j * w), lb, la }'
  echo "$wall" >"$work/$name-$jobs.wall"
}

echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
if [ "$RUNS" -gt 0 ]; then
  spec bench "$RUNS"
  measure bench "$JOBS"
fi
if [ "$SPEEDUP_RUNS" -gt 0 ]; then
  spec speedup "$SPEEDUP_RUNS"
  measure speedup 1
  rm -rf "$work/speedup-1"
  measure speedup "$JOBS"
  awk -v a="$(cat "$work/speedup-1.wall")" -v b="$(cat "$work/speedup-$JOBS.wall")" -v j="$JOBS" 'BEGIN {
    printf "speedup with %d jobs: %.2f, parallel efficiency %.1f %%\n", j, a / b, 100 * a / (b * j) }'
fi
