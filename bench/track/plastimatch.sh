#!/usr/bin/env bash
# Tracking on a sequence rendered by another tool: plastimatch DRRs of the chest CT breathing
# and drifting (bench/track/plastimatch_sequence.py), one cine DICOM XA per view, read by
# `fluoreg case new --sequence`, followed by `fluoreg track --realtime`. Never run by CI.
#
#   FLUOREG_DATA=../shared/data bench/track/plastimatch.sh [FRAMES]   (plastimatch, numpy, pydicom)
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${FLUOREG_DATA:-$(pwd)/../shared/data}"
CT="$DATA/chest_ct.nii.gz"
FRAMES="${1:-45}"
PYTHON="${PYTHON:-python3}"
WORK="${KEEP:-$(mktemp -d)}"
F="${FLUOREG:-./target/release/fluoreg}"
"$PYTHON" bench/peers/ct_to_identity_mha.py "$CT" "$WORK/ct.mha"
"$PYTHON" bench/track/plastimatch_sequence.py "$WORK/ct.mha" "$WORK/seq" "$FRAMES" 15
"$F" case new --volume "$CT" --xray "$WORK/seq/ap.dcm" --xray "$WORK/seq/lat.dcm" --sequence \
  --start 3,-2,4,0,0,0 --out "$WORK/seq/case.toml" > /dev/null
printf 'truth = "truth.jsonl"\n' >> "$WORK/seq/case.toml"
# plastimatch's HU rule: air at or below -800 HU (bench/peers/plastimatch.sh), so that the
# DRRs differ by the renderers alone.
sed -i 's/^values = "hu"$/values = "hu"\nmin_hu = -800.0/' "$WORK/seq/case.toml"
"$F" track "$WORK/seq/case.toml" --out "$WORK/track" --realtime --no-overlay 2> "$WORK/track.log"
"$PYTHON" bench/track/summary.py "$WORK/track/track.jsonl" "plastimatch chest"
