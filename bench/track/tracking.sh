#!/usr/bin/env bash
# The tracking targets of docs/tracking.md as a user meets them: sequences written by
# `fluoreg simulate --motion`, followed by `fluoreg track --realtime` (frames fed at 15 per
# second), each summarised by bench/track/summary.py (latency, mTRE, prediction alone,
# in-plane and depth errors for one view).
#
#   bench/track/tracking.sh OUT [CT]
#
# OUT: a folder for the sequences and tracks; CT (optional): a CT in HU (the chest CT of
# FLUOREG_DATA, for instance), else the built-in phantom. FLUOREG (the binary) defaults to
# target/release/fluoreg. Scenarios: biplane DRRs with 2 % noise and biplane realistic
# radiographs under irregular breathing of 15 mm peak to peak (period 3-5 s) and a 1.5 mm/s
# drift; a sudden 20 mm jump at 2 s; one view (AP) of the breathing DRRs.
set -euo pipefail
out=${1:?usage: tracking.sh OUT [CT]}
ct=${2:-}
here=$(cd "$(dirname "$0")" && pwd)
fluoreg=${FLUOREG:-$here/../../target/release/fluoreg}
frames=${FRAMES:-90}
volume=()
[[ -n "$ct" ]] && volume=(--volume "$ct")
mkdir -p "$out"
breathing="breathing:15:4:0.25,drift:1.5:0:0"
run() {
  local name=$1 motion=$2
  shift 2
  "$fluoreg" simulate "${volume[@]}" --out "$out/$name" --motion "$motion" --frames "$frames" \
    --fps 15 --pose 2,-3,1,1,-1,2 --start 5,-6,3,2,0,1 --seed 7 "$@" > /dev/null
  "$fluoreg" track "$out/$name/case.toml" --out "$out/$name-track" --realtime --no-overlay \
    2> "$out/$name-track.log"
  python3 "$here/summary.py" "$out/$name-track/track.jsonl" "$name"
}
run drr "$breathing" --drr-noise 0.02
run realistic "$breathing"
run jump "breathing:15:4:0.25,jump:2:20:0:0" --drr-noise 0.02
run single "$breathing" --drr-noise 0.02 --views ap:0:0
