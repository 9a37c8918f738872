#!/usr/bin/env bash
# Re-measures every figure of docs/identification.md (release build, about a minute of CPU;
# writes ~230 MB under the output directory, most of it two 10 kHz logs).
#
#   scripts/identification-figures.sh [OUT_DIR]     (default runs/identification-figures)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/identification-figures}
if [ -e "$OUT" ] && [ -n "$(ls -A "$OUT")" ]; then
  echo "error: $OUT exists and is not empty" >&2
  exit 2
fi
mkdir -p "$OUT"
cargo build --release -p pkm-cli >&2
PKM=target/release/pkm
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"

section() { printf '\n===== %s\n' "$1"; }

# 1. The built-in experiment: paper-s2's robot (0.5 kg payload on plate part A, friction),
#    30 s of excitation under computed torque, the 1 kHz log identified.
section "1. excitation (payload 0.5 kg) -> identify"
$PKM simulate excitation --out "$OUT/excitation" --quiet | grep '^| Computed'
time $PKM identify "$OUT/excitation/series-computed-torque.csv" --out "$OUT/identify"

# 2. TSM with the identified parameters on paper-s2 (T2, 100 s), against nominal TSM.
section "2. paper-s2: nominal TSM vs TSM with the identified parameters"
{ $PKM scenario show paper-s2; echo; cat "$OUT/identify/identified.toml"; } > "$OUT/paper-s2-identified.toml"
$PKM simulate "$OUT/paper-s2-identified.toml" --controller TSM --controller "TSM (identified)" \
  --out "$OUT/paper-s2" --quiet | grep -E '^\| (TSM|controller)'

# 3. A plant heavier than its description in every part (the plate's B share kept), no
#    payload: what the nominal model can recover.
section "3. mismatched plant, no payload -> identify"
cat > "$OUT/mismatch.toml" <<'TOML'

[plant.mismatch]
actuator_inertia = { scale = 1.3 }
rear_arm_mass = { scale = 1.15 }
rear_arm_inertia = { scale = 1.15 }
forearm_mass = { scale = 1.2 }
plate_a_mass = { scale = 1.2 }
plate_b_mass = { scale = 1.2 }
tool_inertia = { scale = 1.5 }
TOML
{ $PKM scenario show excitation | sed 's/^mass = 0.5$/mass = 0.0/'; cat "$OUT/mismatch.toml"; } > "$OUT/excitation-mismatch.toml"
$PKM simulate "$OUT/excitation-mismatch.toml" --out "$OUT/excitation-mismatch" --quiet | grep '^| Computed'
$PKM identify "$OUT/excitation-mismatch/series-computed-torque.csv" --out "$OUT/identify-mismatch"

# 4. The same mismatch plus the payload, then TSM on paper-s2 with that plant.
section "4. mismatched plant with the payload -> identify -> TSM on paper-s2"
{ $PKM scenario show excitation; cat "$OUT/mismatch.toml"; } > "$OUT/excitation-mismatch-payload.toml"
$PKM simulate "$OUT/excitation-mismatch-payload.toml" --out "$OUT/excitation-mismatch-payload" --quiet | grep '^| Computed'
$PKM identify "$OUT/excitation-mismatch-payload/series-computed-torque.csv" --out "$OUT/identify-mismatch-payload"
{ $PKM scenario show paper-s2; cat "$OUT/mismatch.toml"; echo; cat "$OUT/identify-mismatch-payload/identified.toml"; } \
  > "$OUT/paper-s2-mismatch-identified.toml"
$PKM simulate "$OUT/paper-s2-mismatch-identified.toml" --controller TSM --controller "TSM (identified)" \
  --out "$OUT/paper-s2-mismatch" --quiet | grep -E '^\| (TSM|controller)'

# 5. Why the excitation runs computed torque: TSM's chattering command, logged at 1 kHz
#    (point samples of the 10 kHz loop) and at 10 kHz, 12 s, no payload.
section "5. TSM logged at 10 kHz and at 1 kHz (every 10th row of the same run)"
{ $PKM scenario show excitation | sed -e 's/^mass = 0.5$/mass = 0.0/' -e 's/^duration = 30.0$/duration = 12.0/' \
    -e 's/^full_rate = false$/full_rate = true/' -e 's/^\[controllers."Computed torque"\]$/[controllers.TSM]/' \
    -e 's/^controller = "computed-torque"$/controller = "tsm"/'; } > "$OUT/excitation-tsm.toml"
$PKM simulate "$OUT/excitation-tsm.toml" --out "$OUT/excitation-tsm" --quiet | grep '^| TSM'
$PKM identify "$OUT/excitation-tsm/series-tsm.csv" --out "$OUT/identify-tsm-10khz" --no-plots
mkdir -p "$OUT/excitation-tsm-1khz"
awk -F, 'NR == 1 || (NR - 2) % 10 == 0' "$OUT/excitation-tsm/series-tsm.csv" > "$OUT/excitation-tsm-1khz/series-tsm.csv"
cp "$OUT/excitation-tsm/scenario.toml" "$OUT/excitation-tsm-1khz/"
$PKM identify "$OUT/excitation-tsm-1khz/series-tsm.csv" --out "$OUT/identify-tsm-1khz" --no-plots
rm "$OUT/excitation-tsm/series-tsm.csv"   # 80 MB; the 1 kHz copy stays

section "reports"
ls "$OUT"/identify*/report.md
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
