#!/usr/bin/env bash
# DICOM XA files made without fluoreg (plastimatch renders, pydicom writes, the geometry from
# the standard's words: bench/peers/make_xa.py), read by `fluoreg case new` and registered from
# a start 5-6 mm / 2-3 degrees off: the final mean TRE per pair of views. Never run by CI.
# Usage: FLUOREG_DATA=../shared/data bench/peers/dicom_geometry.sh   (plastimatch, numpy, pydicom)
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${FLUOREG_DATA:-$(pwd)/../shared/data}"
CT="$DATA/chest_ct.nii.gz"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
python3 bench/peers/ct_to_identity_mha.py "$CT" "$WORK/ct.mha"
cargo build --release -q -p fluoreg-cli
F=./target/release/fluoreg
for pair in "ap:180:0 lat:90:0" "lao30cra20:30:20 rao60:-60:0"; do
  # shellcheck disable=SC2086
  python3 bench/peers/make_xa.py "$WORK/ct.mha" "$WORK" $pair
  names=()
  for v in $pair; do names+=(--xray "$WORK/${v%%:*}.dcm"); done
  $F case new --volume "$CT" "${names[@]}" --start 5,-4,6,3,-2,2 --out "$WORK/case.toml" >/dev/null
  printf '\n[truth]\ntranslation_mm = [0.0, 0.0, 0.0]\nrotation_deg = [0.0, 0.0, 0.0]\n' >> "$WORK/case.toml"
  $F register "$WORK/case.toml" --out "$WORK/result" >/dev/null 2>&1
  python3 -c "import json,sys; r=json.load(open(sys.argv[1]))['result']; print(f\"{sys.argv[2]}: initial mTRE {r['initial_tre_mm']:.2f} mm, final {r['final_tre_mm']:.3f} mm\")" \
    "$WORK/result/result.json" "$pair"
done
