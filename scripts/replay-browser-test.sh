#!/usr/bin/env bash
# The 3D replay in a real browser, headless with a software renderer (not part of `cargo test`).
#
# Builds the replay of a short run for Veloce (4 legs, articulated plate) and for Delta
# (3 legs), opens each at a given frame with chromium and checks that the page reports itself
# ready at that frame and time, that its drawing follows the recorded data (loop closure and
# inverse model within f32 rounding), that a label made of markup stays text, that the 9
# overlaid runs' labels are all shown inside the view without overlapping and the all-runs
# plot's legend names every run, and that a screenshot shows the scene (not a blank canvas).
# Screenshots and DOM dumps are kept in target/replay-artifacts/.
#
# Installs nothing: needs chromium (Debian's `chromium`; .ci/run installs it) and python3.
# Environment: CHROMIUM (browser command), PKM (pkm binary; default: debug build).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)

CHROMIUM=${CHROMIUM:-$(command -v chromium || command -v chromium-browser || command -v google-chrome || true)}
if [ -z "$CHROMIUM" ]; then
  echo "replay-browser-test: no chromium found (Debian: apt-get install chromium; or set CHROMIUM)" >&2
  exit 1
fi
command -v python3 >/dev/null || { echo "replay-browser-test: python3 is needed" >&2; exit 1; }
if [ -z "${PKM:-}" ]; then
  cargo build -q -p pkm-cli
  PKM=$ROOT/target/debug/pkm
fi

ART=$ROOT/target/replay-artifacts
rm -rf "$ART"
mkdir -p "$ART"
FRAME=250          # t = 2.5 s at 100 Hz
EXPECT_T=2.5000
fail=0

# A label made of markup: it must reach the page as text.
EVIL='<img src=x onerror=alert(1)> PD'

cat > "$ART/veloce.toml" <<TOML
name = "replay-veloce"
description = "Veloce, 3 s on T2: the 9 controllers of paper-s1"
robot = "veloce"
duration = 3.0
[trajectory]
kind = "t2"
[outputs]
plots = false
csv = false
[controllers.TSM]
controller = "tsm"
beta = 0.004
gamma = 1.25
rho = 0.75
k1 = 1000.0
k2 = 35.0
[controllers."Adaptive TSM"]
controller = "adaptive-tsm"
beta = 0.004
gamma = 1.25
rho = 0.75
k1 = 1000.0
k2 = 35.0
k3 = 20.0
k4 = 1.0
xi = { m_p = 1.5, I_a = 0.015 }
initial = { m_p = 0.0, I_a = 0.0 }
[controllers."$EVIL"]
controller = "pd"
[controllers.PID]
controller = "pid"
[controllers."Computed torque"]
controller = "computed-torque"
[controllers."Augmented PD"]
controller = "augmented-pd"
[controllers."Slotine-Li"]
controller = "slotine-li"
[controllers."Adaptive TSM, fixed nominal Θ"]
controller = "adaptive-tsm"
beta = 0.004
gamma = 1.25
rho = 0.75
k1 = 1000.0
k2 = 35.0
k3 = 20.0
k4 = 1.0
xi = { m_p = 1.5, I_a = 0.015 }
initial = { m_p = 1.159, I_a = 0.012913333333333336 }
bounds = { m_p = [1.159, 1.159], I_a = [0.012913333333333336, 0.012913333333333336] }
[controllers."Adaptive TSM from nominal Θ"]
controller = "adaptive-tsm"
beta = 0.004
gamma = 1.25
rho = 0.75
k1 = 1000.0
k2 = 35.0
k3 = 20.0
k4 = 1.0
xi = { m_p = 1.5, I_a = 0.015 }
initial = { m_p = 1.159, I_a = 0.012913333333333336 }
TOML
VELOCE_LABELS=("TSM" "Adaptive TSM" "$EVIL" "PID" "Computed torque" "Augmented PD" "Slotine-Li" "Adaptive TSM, fixed nominal Θ" "Adaptive TSM from nominal Θ")
DELTA_LABELS=("PD" "Computed torque")

cat > "$ART/delta.toml" <<TOML
name = "replay-delta"
description = "Delta, 3 s on a small T2: PD and computed torque"
robot = "delta"
duration = 3.0
[plant.friction]
viscous = 0.001
coulomb = 0.002
[trajectory]
kind = "t2"
a = 0.03
b = 0.03
c = 0.01
z0 = -0.25
alpha_amp_deg = 0.0
ramp = 1.0
[outputs]
plots = false
csv = false
[controllers.PD]
controller = "pd"
kp = 40.0
kd = 0.3
[controllers."Computed torque"]
controller = "computed-torque"
TOML

browser() {
  local profile
  profile=$(mktemp -d)
  timeout 180 "$CHROMIUM" --headless --no-sandbox --disable-gpu --use-angle=swiftshader --enable-unsafe-swiftshader \
    --disable-background-networking --disable-component-update --disable-sync --no-first-run \
    --disable-default-apps --mute-audio --hide-scrollbars --window-size=1400,1000 \
    --user-data-dir="$profile" --virtual-time-budget=30000 "$@" 2>>"$ART/chromium.log"
  local rc=$?
  rm -rf "$profile"
  return $rc
}

attr() { # attr NAME FILE: value of data-NAME on the <html> element
  grep -o "<html[^>]*>" "$2" | head -1 | grep -o " data-$1=\"[^\"]*\"" | sed 's/.*="\(.*\)"/\1/' || true
}

for robot in veloce delta; do
  echo "== $robot"
  "$PKM" simulate "$ART/$robot.toml" --quiet --out "$ART/$robot-run" > "$ART/$robot-run.txt"
  page="$ART/$robot-run/replay.html"
  ls -l "$page" | awk '{print "replay.html: " $5 " bytes"}'
  url="file://$page#frame=$FRAME"
  browser --dump-dom "$url" > "$ART/$robot.dom.html" || { echo "FAIL: chromium did not dump the DOM"; fail=1; continue; }
  err=$(attr replay-error "$ART/$robot.dom.html")
  ready=$(attr ready-frame "$ART/$robot.dom.html")
  rtime=$(attr ready-time "$ART/$robot.dom.html")
  closure=$(attr closure-error-m "$ART/$robot.dom.html")
  ik=$(attr ik-error-rad "$ART/$robot.dom.html")
  dof=$(attr dof "$ART/$robot.dom.html")
  echo "ready frame: ${ready:-none} (t = ${rtime:-?} s), dof ${dof:-?}, loop closure ${closure:-?} m, inverse model ${ik:-?} rad${err:+, error: $err}"
  [ -z "$err" ] || { echo "FAIL: the page reports an error"; fail=1; }
  [ "$ready" = "$FRAME" ] || { echo "FAIL: expected data-ready-frame=$FRAME"; fail=1; }
  [ "$rtime" = "$EXPECT_T" ] || { echo "FAIL: expected data-ready-time=$EXPECT_T"; fail=1; }
  want_dof=$([ $robot = veloce ] && echo 4 || echo 3)
  [ "$dof" = "$want_dof" ] || { echo "FAIL: expected $want_dof degrees of freedom"; fail=1; }
  python3 - "$closure" "$ik" <<'PY' || { echo "FAIL: the drawing does not follow the recorded joints and poses"; fail=1; }
import sys
c, k = float(sys.argv[1] or "inf"), float(sys.argv[2] or "inf")
sys.exit(0 if c < 1e-5 and k < 1e-4 else 1)
PY
  if grep -qi "<img" "$ART/$robot.dom.html"; then echo "FAIL: a label was inserted as markup"; fail=1; fi
  if [ $robot = veloce ] && ! grep -qF '&lt;img src=x onerror=alert(1)&gt; PD' "$ART/$robot.dom.html"; then
    echo "FAIL: the markup label is not shown as text"; fail=1
  fi
  if [ $robot = veloce ]; then labels=("${VELOCE_LABELS[@]}"); else labels=("${DELTA_LABELS[@]}"); fi
  python3 - "$ART/$robot.dom.html" "${labels[@]}" <<'PY' || { echo "FAIL: the run labels or the all-runs legend"; fail=1; }
# The overlaid runs' labels: one per run, with its text, inside the view, none overlapping
# another; the all-runs plot's legend: every run, in order.
import sys
from html.parser import HTMLParser

want = sys.argv[2:]

class Dom(HTMLParser):
    def __init__(self):
        super().__init__()
        self.labels, self.legend, self.view = [], [], None
        self.stack = []  # (tag, kind) of open elements
    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        cls = (a.get("class") or "").split()
        kind = None
        if "pkm-labels" in cls:
            self.view = [int(v) for v in a.get("data-view", "0,0").split(",")]
        if "pkm-label" in cls:
            box = a.get("data-box")
            self.labels.append([[int(v) for v in box.split(",")] if box else None, ""])
            kind = "label"
        elif "pkm-legend" in cls and a.get("data-plot") == "all":
            kind = "legend"
        elif "pkm-key" in cls and any(k == "legend" for _, k in self.stack):
            self.legend.append("")
            kind = "key"
        self.stack.append((tag, kind))
    def handle_endtag(self, tag):
        while self.stack:
            if self.stack.pop()[0] == tag:
                break
    def handle_data(self, data):
        kinds = [k for _, k in self.stack]
        if "label" in kinds:
            self.labels[-1][1] += data
        elif "key" in kinds:
            self.legend[-1] += data

d = Dom()
d.feed(open(sys.argv[1], encoding="utf-8").read())
ok = True
texts = [t for _, t in d.labels]
if texts != want:
    print(f"labels {texts}, expected {want}"); ok = False
if d.legend != want:
    print(f"all-runs legend names {len(d.legend)} runs {d.legend}, expected {len(want)} {want}"); ok = False
W, H = d.view or (0, 0)
boxes = [b for b, _ in d.labels]
for (b, t) in d.labels:
    if b is None or b[2] <= 0 or b[3] <= 0:
        print(f"label {t!r} is not shown"); ok = False
    elif b[0] < 0 or b[1] < 0 or b[0] + b[2] > W or b[1] + b[3] > H:
        print(f"label {t!r} at {b} leaves the view {W}x{H}"); ok = False
for i in range(len(boxes)):
    for j in range(i + 1, len(boxes)):
        a, b = boxes[i], boxes[j]
        if a and b and a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]:
            print(f"labels {texts[i]!r} {a} and {texts[j]!r} {b} overlap"); ok = False
print(f"labels: {len(boxes)} shown, none overlapping; all-runs legend: {len(d.legend)} of {len(want)} runs" if ok else "")
sys.exit(0 if ok else 1)
PY
  browser --screenshot="$ART/replay-$robot.png" "$url" >/dev/null || { echo "FAIL: no screenshot"; fail=1; continue; }
  python3 scripts/replay-png-check.py "$ART/replay-$robot.png" || { echo "FAIL: the screenshot looks blank"; fail=1; }
done

echo "artefacts: $ART"
if [ $fail -ne 0 ]; then
  echo "replay browser test: FAILED" >&2
  exit 1
fi
echo "replay browser test: passed"
