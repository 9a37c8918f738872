#!/usr/bin/env bash
# Measures the real-time targets of docs/realtime.md on this machine, with release builds and
# default settings, and prints the figures with the load they were measured under:
#
#   realtime  TRIES runs of `pkm plant serve` + `pkm rt --rate 10000 --duration DURATION`,
#             adaptive TSM, the scenario's own supervisor limits: completions, deadline misses,
#             wake-up lateness and round trip (p50/p99/p99.9/max), what --wait auto chose
#   garbage   the same while a sender throws 200 garbage datagrams per second at the plant
#   plug      SIGKILL of the plant during a run: the controller's stop, its cause, exit code,
#             and how long after the kill it came
#   lockstep  100 s of paper-s1 in lockstep over loopback UDP (10^6 exchanges): wall time,
#             cost per exchange beside the loopback round-trip floor, and the metrics and
#             estimates compared with `pkm simulate paper-s1 --controller adaptive-tsm`, bit for
#             bit
#
#   live      TRIES pairs of runs at 10 kHz over UDP, alternating: without, then with --live
#             (500 Hz), headless chromium on the live page and --record: compute time,
#             deadline misses, lateness and round trip of each (not part of `all`)
#
# Usage: scripts/rt-measure.sh [realtime|garbage|plug|lockstep|live|all]   (default all)
# Environment: TRIES (10), DURATION (10 s), OUT (runs/rt-measure-DATE).
# The machine should be otherwise idle: the script prints `uptime` before each part.
set -euo pipefail
cd "$(dirname "$0")/.."

WHAT=${1:-all}
TRIES=${TRIES:-10}
DURATION=${DURATION:-10}
OUT=${OUT:-runs/rt-measure-$(date +%Y%m%d-%H%M%S)}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)

echo "building (release)..." >&2
cargo build -q --release -p pkm-cli
cargo build -q --release -p pkm-rt --example udp_floor
PKM=$PWD/target/release/pkm
FLOOR=$PWD/target/release/examples/udp_floor

load() { echo "load: $(uptime | sed 's/.*load average/load average/') ($(nproc) CPUs)"; }

# plant_start LOGNAME ARGS...: starts `pkm plant serve` in the background; sets ADDR, PLANT_PID
plant_start() {
  local name=$1; shift
  "$PKM" plant serve --scenario paper-s1 --bind 127.0.0.1:0 "$@" >"$OUT/$name.out" 2>"$OUT/$name.err" &
  PLANT_PID=$!
  for _ in $(seq 200); do
    # on stdout, or on stderr with --json (stdout is then the JSON document only)
    if cat "$OUT/$name.out" "$OUT/$name.err" 2>/dev/null | grep -q '^listening on'; then break; fi
    sleep 0.05
  done
  ADDR=$(cat "$OUT/$name.out" "$OUT/$name.err" | sed -n 's/^listening on //p' | head -1)
  [ -n "$ADDR" ] || { echo "the plant did not start:"; cat "$OUT/$name.err"; exit 1; }
}

realtime() {
  echo "## real time: $TRIES × $DURATION s at 10 kHz, adaptive TSM, default settings"
  load
  for i in $(seq "$TRIES"); do
    plant_start "plant-$i" --once --json
    set +e
    "$PKM" rt --scenario paper-s1 --controller "Adaptive TSM" --plant "$ADDR" --duration "$DURATION" \
      --quiet --out "$OUT/rt-$i.json" >"$OUT/rt-$i.out" 2>"$OUT/rt-$i.err"
    echo "$?" >"$OUT/rt-$i.code"
    set -e
    wait "$PLANT_PID" || true
  done
  load
  python3 - "$OUT" "$TRIES" <<'EOF'
import json, os, sys
out, tries = sys.argv[1], int(sys.argv[2])
rows, done = [], 0
for i in range(1, tries + 1):
    p = os.path.join(out, "rt-%d.json" % i)
    if not os.path.exists(p):
        rows.append("| %d | no report: %s |" % (i, open(os.path.join(out, "rt-%d.err" % i)).read().strip()[-200:]))
        continue
    r = json.load(open(p))
    st = r["status"]
    ok = st["status"] == "completed"
    done += ok
    t = r["timing"]
    lat, rtt = t["lateness"], t.get("round_trip") or {}
    cyc = r["cycles_run"] + r["deadlines"]["skipped_cycles"]
    plant = {}
    for line in open(os.path.join(out, "plant-%d.out" % i)):
        if line.startswith("{"):
            plant = json.loads(line)
    pw = (plant.get("wait") or {}).get("chosen", "?")
    rows.append("| %d | %s | %d | %.3f %% | %.1f / %.1f / %.1f / %.0f | %s | %s / %s | %s |" % (
        i, "completed" if ok else "stopped at %.3f s: %s" % (st["t_s"], st["cause_kind"]),
        r["deadlines"]["misses"], 100.0 * r["deadlines"]["misses"] / max(cyc, 1),
        lat["p50_us"], lat["p99_us"], lat["p999_us"], lat["max_us"],
        "%.1f / %.1f / %.1f / %.0f" % (rtt["p50_us"], rtt["p99_us"], rtt["p999_us"], rtt["max_us"]) if rtt else "–",
        r["wait"]["chosen"] if r.get("wait") else "–", pw, "%.4f" % r["tracking"]["rmse_q_deg"]))
print("| try | status | misses | of cycles | lateness p50 / p99 / p99.9 / max µs | round trip p50 / p99 / p99.9 / max µs | wait rt / plant | RMSE_q deg |")
print("|---:|---|---:|---:|---|---|---|---:|")
print("\n".join(rows))
print("\n%d of %d tries completed" % (done, tries))
EOF
}

garbage() {
  echo "## real time with 200 garbage datagrams per second at the plant ($DURATION s)"
  load
  plant_start plant-garbage --json
  python3 - "${ADDR#udp://}" >"$OUT/garbage.sent" <<'EOF' &
import os, signal, socket, sys, time
host, port = sys.argv[1].rsplit(":", 1)
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
n, t, stop = 0, time.monotonic(), []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
while not stop:
    s.sendto(os.urandom(n % 200), (host, int(port)))  # every length from 0 to 199 bytes
    n += 1
    t += 0.005
    time.sleep(max(0.0, t - time.monotonic()))
print(n)
EOF
  SENDER=$!
  set +e
  "$PKM" rt --scenario paper-s1 --controller "Adaptive TSM" --plant "$ADDR" --duration "$DURATION" \
    --quiet --out "$OUT/rt-garbage.json" >"$OUT/rt-garbage.out" 2>"$OUT/rt-garbage.err"
  echo "$?" >"$OUT/rt-garbage.code"
  kill -TERM "$SENDER"; wait "$SENDER"
  sleep 0.2
  kill -TERM "$PLANT_PID"; wait "$PLANT_PID"
  set -e
  load
  python3 - "$OUT" <<'EOF'
import json, os, sys
out = sys.argv[1]
r = json.load(open(os.path.join(out, "rt-garbage.json")))
p = [json.loads(l) for l in open(os.path.join(out, "plant-garbage.out")) if l.startswith("{")][0]["plant_server"]
sent = int(open(os.path.join(out, "garbage.sent")).read().split()[0])
rej = p["rejected"]
malformed = sum(rej[k] for k in ("bad_length", "bad_magic", "bad_version", "bad_kind", "bad_joints", "bad_checksum", "non_finite"))
st = r["status"]
cyc = r["cycles_run"] + r["deadlines"]["skipped_cycles"]
print("run: %s; deadline misses %d (%.3f %% of cycles)" % (
    "completed" if st["status"] == "completed" else "stopped at %.3f s: %s" % (st["t_s"], st["cause"]),
    r["deadlines"]["misses"], 100.0 * r["deadlines"]["misses"] / max(cyc, 1)))
print("garbage: %d sent, %d rejected as malformed (%s): %s" % (
    sent, malformed, ", ".join("%s=%d" % (k, v) for k, v in rej.items() if v),
    "every one" if malformed == sent else "MISSING %d" % (sent - malformed)))
print("plant: %d datagrams received, %d commands applied, %d rejected in all" % (
    p["received"], p["applied"], sum(rej.values())))
EOF
}

plug() {
  echo "## pulling the plant's plug (SIGKILL) 3 s into a 20 s run at 10 kHz"
  load
  plant_start plant-plug
  set +e
  "$PKM" rt --scenario paper-s1 --controller "Adaptive TSM" --plant "$ADDR" --duration 20 \
    --quiet --out "$OUT/rt-plug.json" >"$OUT/rt-plug.out" 2>"$OUT/rt-plug.err" &
  RT=$!
  sleep 3
  kill -9 "$PLANT_PID"
  KILLED=$(date +%s%N)
  wait "$RT"
  CODE=$?
  ENDED=$(date +%s%N)
  set -e
  echo "pkm rt exit code $CODE, $(( (ENDED - KILLED) / 1000000 )) ms after the kill (process exit, report written)"
  python3 - "$OUT" <<'EOF'
import json, os, sys
r = json.load(open(os.path.join(sys.argv[1], "rt-plug.json")))
st = r["status"]
print("cause: %s: %s" % (st["cause_kind"], st["cause"]))
print("stopped at t = %.4f s, %.4f s of wall time after the loop started; longest run without a fresh measurement %d cycles (budget %d)"
      % (st["t_s"], st["wall_s"], r["measurements"]["max_missing_run"], r["measurements"]["watchdog_periods"]))
EOF
}

lockstep() {
  echo "## lockstep: 100 s of paper-s1 over loopback UDP (10^6 exchanges), adaptive TSM"
  load
  plant_start plant-lockstep --lockstep --once --json
  T0=$(date +%s%N)
  "$PKM" rt --scenario paper-s1 --controller "Adaptive TSM" --plant "$ADDR" --lockstep \
    --quiet --out "$OUT/rt-lockstep.json" >"$OUT/rt-lockstep.out" 2>"$OUT/rt-lockstep.err"
  T1=$(date +%s%N)
  wait "$PLANT_PID"
  echo "pkm rt --lockstep: $(( (T1 - T0) / 1000000 )) ms for the whole command (start, 10^6 exchanges, report)"
  "$FLOOR" 1000000
  "$PKM" simulate paper-s1 --controller adaptive-tsm --json --quiet --out "$OUT/sim" >"$OUT/sim.json"
  load
  python3 - "$OUT" <<'EOF'
import json, os, sys
out = sys.argv[1]
r = json.load(open(os.path.join(out, "rt-lockstep.json")))
p = [json.loads(l) for l in open(os.path.join(out, "plant-lockstep.out")) if l.startswith("{")][0]["plant_server"]
sim = json.load(open(os.path.join(out, "sim.json")))["runs"][0]
ex = r["timing"]["period"]
print("loop: %d exchanges in %.3f s = %.2f µs per exchange (exchange p50 %.1f / p99 %.1f / p99.9 %.1f / max %.0f µs; round trip p50 %.1f µs)"
      % (r["cycles_run"], r["elapsed_s"], 1e6 * r["elapsed_s"] / r["cycles_run"], ex["p50_us"], ex["p99_us"], ex["p999_us"], ex["max_us"],
         r["timing"]["round_trip"]["p50_us"]))
bad = []
for window, ctrl, plant, s in (("metrics", r["tracking"], p["session_reports"][0]["metrics"], sim["metrics"]),
                               ("steady", r["tracking_steady"], p["session_reports"][0]["steady_metrics"], sim["steady_metrics"])):
    for k, v in s.items():
        got = ctrl[k] if k in ctrl else plant[k]
        if got != v:
            bad.append("%s.%s: %r != %r" % (window, k, got, v))
n = len(sim["metrics"]) + len(sim["steady_metrics"])
print("metrics and estimates vs pkm simulate: %s" % ("all %d values equal, bit for bit" % n if not bad else "DIFFER: " + "; ".join(bad)))
EOF
}

live() {
  echo "## the cost of watching: $TRIES pairs of $DURATION s at 10 kHz over UDP, without and with --live (500 Hz) + a browser on the live page + --record"
  load
  local chromium
  chromium=${CHROMIUM:-$(command -v chromium || command -v chromium-browser || true)}
  [ -n "$chromium" ] || { echo "live: needs chromium (apt-get install chromium, or set CHROMIUM)"; exit 1; }
  for i in $(seq "$TRIES"); do
    for mode in off on; do
      plant_start "live-plant-$mode-$i" --once --json
      set +e
      if [ "$mode" = off ]; then
        "$PKM" rt --scenario paper-s1 --controller "Adaptive TSM" --plant "$ADDR" --duration "$DURATION" \
          --quiet --replay none --out "$OUT/live-$mode-$i.json" >/dev/null 2>"$OUT/live-$mode-$i.err"
        echo "$?" >"$OUT/live-$mode-$i.code"
      else
        "$PKM" rt --scenario paper-s1 --controller "Adaptive TSM" --plant "$ADDR" --duration "$DURATION" \
          --quiet --replay none --out "$OUT/live-$mode-$i.json" --live 127.0.0.1:0 --live-wait 60 \
          --record "$OUT/live-$i.mcap" >/dev/null 2>"$OUT/live-$mode-$i.err" &
        local rt_pid=$! url=
        for _ in $(seq 200); do
          url=$(sed -n 's/.*the live page: \(http:[^ ]*\).*/\1/p' "$OUT/live-$mode-$i.err" | head -1)
          [ -n "$url" ] && break
          sleep 0.05
        done
        local profile
        profile=$(mktemp -d)
        setsid "$chromium" --headless --no-sandbox --disable-gpu --use-angle=swiftshader --enable-unsafe-swiftshader \
          --remote-debugging-port=0 --user-data-dir="$profile" --window-size=1400,1000 "$url" >/dev/null 2>&1 &
        local browser=$!
        wait "$rt_pid"
        echo "$?" >"$OUT/live-$mode-$i.code"
        kill -9 -- "-$browser" 2>/dev/null || true
        wait "$browser" 2>/dev/null || true
        rm -rf "$profile" "$OUT/live-$i.mcap"
      fi
      set -e
      wait "$PLANT_PID" || true
    done
  done
  load
  python3 - "$OUT" "$TRIES" <<'EOF'
import json, os, sys
out, tries = sys.argv[1], int(sys.argv[2])
print("| try | watched | status | misses | compute p50 / p99 / max µs | lateness p99 / max µs | round trip p50 / p99 µs | served, recorded, dropped in the loop |")
print("|---:|---|---|---:|---|---|---|---|")
for i in range(1, tries + 1):
    for mode in ("off", "on"):
        p = os.path.join(out, "live-%s-%d.json" % (mode, i))
        if not os.path.exists(p):
            print("| %d | %s | no report: %s |" % (i, mode, open(p.replace(".json", ".err")).read().strip()[-200:]))
            continue
        r = json.load(open(p))
        st, t = r["status"], r["timing"]
        c, lat, rtt = t["compute"], t["lateness"], t.get("round_trip") or {}
        live = r["settings"].get("live") or {}
        extra = "–"
        if live:
            rec = live.get("recording") or [None, 0]
            srv = live.get("server") or {}
            extra = "%d frames to %d client(s), %d messages recorded, %d dropped" % (
                live.get("frames_served", 0), srv.get("clients", 0), rec[1], live.get("frames_dropped_in_loop", 0))
        print("| %d | %s | %s | %d | %.3f / %.3f / %.0f | %.1f / %.0f | %.1f / %.1f | %s |" % (
            i, "yes" if mode == "on" else "no",
            "completed" if st["status"] == "completed" else "stopped at %.3f s: %s" % (st["t_s"], st["cause_kind"]),
            r["deadlines"]["misses"], c["p50_us"], c["p99_us"], c["max_us"], lat["p99_us"], lat["max_us"],
            rtt.get("p50_us", float("nan")), rtt.get("p99_us", float("nan")), extra))
EOF
}

case "$WHAT" in
  realtime) realtime ;;
  garbage) garbage ;;
  plug) plug ;;
  lockstep) lockstep ;;
  live) live ;;
  all) realtime; garbage; plug; lockstep ;;
  *) echo "usage: $0 [realtime|garbage|plug|lockstep|live|all]" >&2; exit 2 ;;
esac
echo "files: $OUT"
