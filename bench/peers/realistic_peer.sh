#!/usr/bin/env bash
# Registration on processed radiographs made by another chain than fluoreg's simulator
# (bench/peers/realistic_peer.py: plastimatch DRRs, numpy processing, pydicom XA files read by
# `fluoreg case new`): the chest CT, AP + lateral, starts 5-20 mm mTRE, the MRF and the
# simplex with the default settings. Never run by CI.
# Usage: FLUOREG_DATA=../shared/data bench/peers/realistic_peer.sh   (plastimatch, numpy, pydicom)
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${FLUOREG_DATA:-$(pwd)/../shared/data}"
CT="$DATA/chest_ct.nii.gz"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
python3 bench/peers/ct_to_identity_mha.py "$CT" "$WORK/ct.mha"
cargo build --release -q -p fluoreg-cli
F=./target/release/fluoreg
python3 bench/peers/realistic_peer.py "$WORK/ct.mha" "$WORK" 1 ap:180:0 lat:90:0 >/dev/null
cp "$WORK"/ap.dcm "$WORK"/lat.dcm "${KEEP:-$WORK}/" 2>/dev/null || true
for start in 3,-2,2,1,-1,1 5,-4,6,3,-2,2 -8,6,-5,-2,3,-4 10,-8,6,4,-3,3 -12,9,10,-5,4,6 15,-10,-12,6,5,-5; do
  $F case new --volume "$CT" --xray "$WORK/ap.dcm" --xray "$WORK/lat.dcm" --start "$start" \
    --out "$WORK/case.toml" >/dev/null 2>&1
  printf '\n[truth]\ntranslation_mm = [0.0, 0.0, 0.0]\nrotation_deg = [0.0, 0.0, 0.0]\n' >> "$WORK/case.toml"
  for optimizer in mrf simplex; do
    sed "s/^# \[method\].*/[method]\noptimizer = \"$optimizer\"/" "$WORK/case.toml" > "$WORK/case_$optimizer.toml"
    $F register "$WORK/case_$optimizer.toml" --out "$WORK/result" >/dev/null 2>&1
    python3 -c "import json,sys; r=json.load(open(sys.argv[1]))['result']; print(f\"start {sys.argv[2]} {sys.argv[3]}: initial mTRE {r['initial_tre_mm']:.2f} mm, final {r['final_tre_mm']:.3f} mm, {r['confidence']['verdict']}\")" \
      "$WORK/result/result.json" "$start" "$optimizer"
  done
done
