#!/usr/bin/env bash
# The tests that only real time can pass, kept out of the default `cargo test` because they
# need a quiet machine: the 10 kHz loop over UDP holding its deadlines, lost and late answers
# ridden out within the watchdog budget, the watchdog on a pulled plug, garbage at the plant
# while it serves, the overrun policy, the in-process loop keeping its schedule.
#
# Usage: scripts/rt-timing.sh [extra cargo test arguments]
# Run it on an otherwise idle machine (it prints `uptime` first and warns under load).
set -euo pipefail
cd "$(dirname "$0")/.."

cpus=$(nproc)
load=$(cut -d' ' -f1 /proc/loadavg)
echo "load: $(uptime | sed 's/.*load average/load average/') ($cpus CPUs)"
if awk -v l="$load" -v c="$cpus" 'BEGIN { exit !(l > 0.5 * c) }'; then
  echo "warning: the 1-minute load average ($load) is above half the CPUs: these tests may fail for want of CPU time" >&2
fi

cargo test --release -p pkm-plant --test sim_loop "$@" -- --ignored --test-threads 1
cargo test --release -p pkm-cli --test rt_udp "$@" -- --ignored --test-threads 1
echo "load: $(uptime | sed 's/.*load average/load average/')"
