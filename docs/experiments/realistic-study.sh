#!/usr/bin/env bash
# The issue-15 study (docs/realistic-xrays.md): realistic targets from fluoreg's simulator,
# starts spread over 0..20 mm of initial mTRE, 40 runs per setting, the MRF and the simplex.
# Run from the repository root: FLUOREG_DATA=../shared/data bash docs/experiments/realistic-study.sh
# A finished folder is skipped; an interrupted one resumes. About 90 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/../.."
F="cargo run --release -q -p fluoreg-cli --"
D=docs/experiments
CHEST="${FLUOREG_DATA:?set FLUOREG_DATA to the shared data folder}/chest_ct.nii.gz"
run() { # folder, flags...
    local out=$D/$1
    shift
    if [ -f "$out/summary.md" ]; then echo "done: $out"; return; fi
    $F experiment capture-range --runs 40 --capture-max-mm 20 --targets realistic --seed 11 \
        --out "$out" --resume "$@"
}
# The phantom: the simulator's settings one at a time from the default (the harder end of
# each range, and the other two intensity models).
run realistic-phantom-default
for setting in "kvp 60" "kvp 120" "scatter-to-primary 2" "photons-per-pixel 1000" \
    "unsharp-strength 3" "display-lut linear" "xray-output raw" "xray-output line-integral"; do
    set -- $setting
    run "realistic-phantom-$1-$2" "--$1" "$2"
done
# The chest CT at half resolution: every measure at the default settings.
C=(--volume "$CHEST" --volume-downsample 1)
for m in local-ncc:11 nmi grad-ncc:1 ncc multiscale-ncc grad-diff mi ssd pattern-intensity; do
    run "realistic-chest-${m%%:*}" "${C[@]}" --metric "$m"
done
# The chest CT: the lowest dose and the most scatter with the default measure.
for setting in "photons-per-pixel 1000" "scatter-to-primary 2"; do
    set -- $setting
    run "realistic-chest-$1-$2" "${C[@]}" "--$1" "$2"
done
# The paper's one-view protocol with realistic targets, on the phantom.
[ -f $D/realistic-phantom-one-view/summary.md ] || $F experiment one-view --runs 40 \
    --targets realistic --seed 11 --out $D/realistic-phantom-one-view --resume
