#!/usr/bin/env bash
# The confidence calibration (docs/confidence.md): experiments with starts large enough to fail,
# DRR targets and realistic ones, two views and one, on the phantom and the chest CT.
# Run from the repository root: FLUOREG_DATA=../shared/data bash docs/experiments/confidence-study.sh
# A finished folder is skipped; an interrupted one resumes. About 20 minutes on 2 cores (2026-12-16, the slab marcher).
# FLUOREG overrides the binary (default: cargo run --release).
set -euo pipefail
cd "$(dirname "$0")/../.."
F="${FLUOREG:-cargo run --release -q -p fluoreg-cli --}"
D=docs/experiments
CHEST="${FLUOREG_DATA:?set FLUOREG_DATA to the shared data folder}/chest_ct.nii.gz"
run() { # folder, protocol, flags...
    local out=$D/$1 protocol=$2
    shift 2
    if [ -f "$out/summary.md" ]; then echo "done: $out"; return; fi
    $F experiment "$protocol" --out "$out" --resume "$@"
}
# DRR targets, 20 % noise: two views with offsets to 100-120 mm (failures), one view.
run confidence-phantom-two-view two-view --runs 100 --optimizers simplex,mrf \
    --max-translation-mm 100 --max-rotation-deg 40 --seed 5
run confidence-chest-two-view two-view --volume "$CHEST" --volume-downsample 1 --runs 100 \
    --optimizers simplex --max-translation-mm 120 --max-rotation-deg 45 --seed 7
run confidence-phantom-one-view one-view --runs 60 --optimizers simplex,mrf
# Noisier DRR targets (30 and 50 % uniform noise), the issue's other case for the sd's scale.
run confidence-phantom-two-view-noise-30 two-view --runs 30 --optimizers simplex,mrf \
    --noise 0.3 --seed 13
run confidence-phantom-two-view-noise-50 two-view --runs 30 --optimizers simplex,mrf \
    --noise 0.5 --seed 17
# Realistic targets (docs/realistic-xrays.md): the default measure, the measure whose MRF
# runs end in false minima (grad-ncc), and the one-view protocol.
R=(--targets realistic --seed 11)
run confidence-realistic-phantom capture-range --runs 40 --capture-max-mm 20 "${R[@]}"
run confidence-realistic-chest capture-range --runs 40 --capture-max-mm 20 "${R[@]}" \
    --volume "$CHEST" --volume-downsample 1
run confidence-realistic-chest-grad-ncc capture-range --runs 40 --capture-max-mm 20 "${R[@]}" \
    --volume "$CHEST" --volume-downsample 1 --metric grad-ncc:1
run confidence-realistic-phantom-one-view one-view --runs 40 "${R[@]}"
