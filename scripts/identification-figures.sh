#!/usr/bin/env bash
# Re-measures every figure of docs/identification.md: release build, about 15 s of run time
# on the project's 2-core machine. Leaves about 280 MB in OUT_DIR, mostly the 1 kHz series of
# the two 100 s paper-s2 runs; the 10 kHz identification logs (82 MB each) are deleted once
# identified unless KEEP_LOGS=1.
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
drop_log() { if [ "${KEEP_LOGS:-0}" != 1 ]; then rm -f "$1"; fi; }

# A plant heavier than its description in every part, the plate's B share ρ kept
# (plate parts and forearms scaled alike).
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

# 1. The built-in experiment: paper-s2's robot (0.5 kg payload on plate part A, friction),
#    12 s of excitation under nominal TSM, logged at 10 kHz, identified.
section "1. excitation (0.5 kg payload) -> identify"
$PKM simulate excitation --out "$OUT/excitation" --quiet | grep '^| TSM'
time $PKM identify "$OUT/excitation/series-tsm.csv" --out "$OUT/identify"
drop_log "$OUT/excitation/series-tsm.csv"

# 2. TSM with the identified parameters on paper-s2 (T2, 100 s), against nominal TSM.
section "2. paper-s2: nominal TSM vs TSM with the identified parameters"
{ $PKM scenario show paper-s2; echo; cat "$OUT/identify/identified.toml"; } > "$OUT/paper-s2-identified.toml"
$PKM simulate "$OUT/paper-s2-identified.toml" --controller TSM --controller "TSM (identified)" \
  --out "$OUT/paper-s2" --quiet | grep -E '^\| (TSM|controller)'

# 3. The mismatched plant without payload: what the nominal model can recover. Its log is
#    also identified from every tenth sample (a 1 kHz log of the 10 kHz loop).
section "3. mismatched plant, no payload -> identify (10 kHz log, then its 1 kHz subsample)"
{ $PKM scenario show excitation | sed 's/^mass = 0.5$/mass = 0.0/'; cat "$OUT/mismatch.toml"; } > "$OUT/excitation-mismatch.toml"
$PKM simulate "$OUT/excitation-mismatch.toml" --out "$OUT/excitation-mismatch" --quiet | grep '^| TSM'
$PKM identify "$OUT/excitation-mismatch/series-tsm.csv" --out "$OUT/identify-mismatch"
mkdir -p "$OUT/excitation-mismatch-1khz"
awk -F, 'NR == 1 || (NR - 2) % 10 == 0' "$OUT/excitation-mismatch/series-tsm.csv" > "$OUT/excitation-mismatch-1khz/series-tsm.csv"
cp "$OUT/excitation-mismatch/scenario.toml" "$OUT/excitation-mismatch-1khz/"
$PKM identify "$OUT/excitation-mismatch-1khz/series-tsm.csv" --out "$OUT/identify-mismatch-1khz" --no-plots
echo "-- the same 10 kHz log with the torque timing ignored (0) and 1 ms off (the right value is 0.15 ms):"
for d in 0 0.00115; do
  $PKM identify "$OUT/excitation-mismatch/series-tsm.csv" --out "$OUT/identify-mismatch-delay-$d" --no-plots \
    --torque-delay "$d" | grep -E '^  (m_p|I_a|f_v)|held-out'
done
drop_log "$OUT/excitation-mismatch/series-tsm.csv"

# 4. The same mismatch plus the payload, then TSM on paper-s2 with that plant.
section "4. mismatched plant with the payload -> identify -> TSM on paper-s2"
{ $PKM scenario show excitation; cat "$OUT/mismatch.toml"; } > "$OUT/excitation-mismatch-payload.toml"
$PKM simulate "$OUT/excitation-mismatch-payload.toml" --out "$OUT/excitation-mismatch-payload" --quiet | grep '^| TSM'
$PKM identify "$OUT/excitation-mismatch-payload/series-tsm.csv" --out "$OUT/identify-mismatch-payload"
drop_log "$OUT/excitation-mismatch-payload/series-tsm.csv"
{ $PKM scenario show paper-s2; cat "$OUT/mismatch.toml"; echo; cat "$OUT/identify-mismatch-payload/identified.toml"; } \
  > "$OUT/paper-s2-mismatch-identified.toml"
$PKM simulate "$OUT/paper-s2-mismatch-identified.toml" --controller TSM --controller "TSM (identified)" \
  --out "$OUT/paper-s2-mismatch" --quiet | grep -E '^\| (TSM|controller)'

section "reports"
ls "$OUT"/identify*/report.md
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
