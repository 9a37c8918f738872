#!/usr/bin/env bash
# The EtherCAT loop in real time over a veth pair, the virtual drives (pkm-vdrives) in their
# own network namespace: `pkm rt` with paper-s1 / Adaptive TSM against 4 virtual axes, at
# 1 kHz (TRIES tries of DURATION s) and at 10 kHz (one of DURATION s). For each run: how it
# ended, deadline misses, the cycle's start lateness and the exchange's time (p50 / p99 / max,
# µs), frames lost (cycles without a fresh measurement). The reports are kept in OUT.
#
# Usage: sudo scripts/ethercat-timing.sh [TRIES [DURATION]]      (defaults 10 and 60)
# Environment: PKM, PKM_VDRIVES (default the release builds: cargo build --release -p pkm-cli
# -p pkm-ethercat), OUT (default runs/ethercat-timing-TIME), RATES (default "1000 10000").
# Run it on an otherwise quiet machine (it prints the load first and warns under load).
set -euo pipefail
cd "$(dirname "$0")/.."

tries=${1:-10}
duration=${2:-60}
pkm=${PKM:-target/release/pkm}
vdrives=${PKM_VDRIVES:-target/release/pkm-vdrives}
out=${OUT:-runs/ethercat-timing-$(date +%s)}
rates=${RATES:-1000 10000}
hw=examples/hw/veloce-example.toml

if [[ $(id -u) != 0 ]]; then
  echo "error: needs root (a network namespace, a veth pair, raw sockets)" >&2
  exit 2
fi
for b in "$pkm" "$vdrives"; do
  if [[ ! -x $b ]]; then
    echo "error: no $b (cargo build --release -p pkm-cli -p pkm-ethercat, or set PKM / PKM_VDRIVES)" >&2
    exit 2
  fi
done
if ! [[ $tries =~ ^[1-9][0-9]*$ && $duration =~ ^[0-9]+(\.[0-9]+)?$ ]]; then
  echo "error: TRIES a whole number ≥ 1, DURATION a number of seconds (got '$tries' '$duration')" >&2
  exit 2
fi
mkdir -p "$out"

cpus=$(nproc)
load=$(cut -d' ' -f1 /proc/loadavg)
echo "load: $(uptime | sed 's/.*load average/load average/') ($cpus CPUs)"
if awk -v l="$load" -v c="$cpus" 'BEGIN { exit !(l > 0.5 * c) }'; then
  echo "warning: the 1-minute load average ($load) is above half the CPUs: the figures will show it" >&2
fi

ns=pkmtiming-$$
master=pkmtimm
drives_if=pkmtimd
drives_pid=
cleanup() {
  if [[ -n $drives_pid ]]; then kill "$drives_pid" 2>/dev/null || true; wait "$drives_pid" 2>/dev/null || true; fi
  drives_pid=
  ip link del "$master" 2>/dev/null || true
  ip netns del "$ns" 2>/dev/null || true
}
trap cleanup EXIT

# one run: RATE TRY → a line of figures
run() {
  local rate=$1 try=$2
  local report="$out/rt-${rate}hz-try${try}.json" err="$out/rt-${rate}hz-try${try}.err" log="$out/vdrives-${rate}hz-try${try}.log"
  cleanup
  ip netns add "$ns"
  ip link add "$master" type veth peer name "$drives_if" netns "$ns"
  ip link set "$master" up
  ip -n "$ns" link set "$drives_if" up
  ip netns exec "$ns" "$vdrives" --iface "$drives_if" --hw "$hw" --scenario paper-s1 \
    --rate "$rate" --duration "$duration" --idle-s 5 2>"$log" &
  drives_pid=$!
  for _ in $(seq 100); do
    grep -q "listening on" "$log" && break
    sleep 0.1
  done
  local code=0
  "$pkm" rt --scenario paper-s1 --controller "Adaptive TSM" --plant "ethercat://$master" --hw "$hw" \
    --rate "$rate" --duration "$duration" --out "$report" --quiet >/dev/null 2>"$err" || code=$?
  cleanup
  python3 - "$report" "$rate" "$try" "$code" <<'PY'
import json, sys
path, rate, tr, code = sys.argv[1:]
try:
    r = json.load(open(path))
except OSError:
    err = open(path.replace(".json", ".err")).read().strip().splitlines()
    print(f"{rate} Hz try {tr}: no report (exit {code}): {err[-1] if err else ''}")
    sys.exit(0)
t, d, m = r["timing"], r["deadlines"], r["measurements"]
late, io = t["lateness"], t["plant_io"]
st = r["status"]
how = st["status"] + (f" ({st['cause']})" if st.get("cause") else "")
share = d["misses"] / max(r["cycles_run"], 1)
print(f"{rate} Hz try {tr}: {how}; {r['cycles_run']} cycles in {r['elapsed_s']:.1f} s; "
      f"deadline misses {d['misses']} ({100 * share:.3f} %, max {d['max_consecutive_misses']} in a row); "
      f"lateness p50/p99/max {late['p50_us']:.0f}/{late['p99_us']:.0f}/{late['max_us']:.0f} µs; "
      f"exchange p50/p99/max {io['p50_us']:.0f}/{io['p99_us']:.0f}/{io['max_us']:.0f} µs; "
      f"frames lost {m['missing_cycles']}")
ok = st["status"] == "completed" and share <= 0.001
open(path + ".ok", "w").write("1" if ok else "0")
PY
}

for rate in $rates; do
  n=$tries
  [[ $rate == 1000 ]] || n=1
  good=0
  for k in $(seq "$n"); do
    run "$rate" "$k"
    [[ -f $out/rt-${rate}hz-try$k.json.ok && $(cat "$out/rt-${rate}hz-try$k.json.ok") == 1 ]] && good=$((good + 1))
  done
  echo "$rate Hz: $good of $n runs completed with deadline misses ≤ 0.1 %"
done
echo "load: $(uptime | sed 's/.*load average/load average/')"
echo "reports: $out"
