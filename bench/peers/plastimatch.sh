#!/usr/bin/env bash
# plastimatch (exact Siddon) and fluoreg side by side on the same machine, at the reference
# AP geometry of docs/reference-geometry.md: the chest CT centred on the isocentre, source 850 mm,
# detector 1020 mm, 256 x 256 px of 1.5 mm and 512 x 512 px of 0.75 mm. Prints each tool's median time per DRR over
# REPEATS runs (volume loading excluded: plastimatch's own "Total time" minus its "I/O time")
# and fluoreg's / plastimatch's ratio; then the relative RMS difference of fluoreg's DRRs from
# plastimatch's, pixel by pixel (compare_drr.py).
#
# Usage: bench/peers/plastimatch.sh   (FLUOREG_DATA defaults to ../shared/data; REPEATS=5)
#
# Notes on plastimatch 1.9.4 found while writing this: with an explicit --nrm it renders one
# view whatever -a says, so each run times one DRR; its DRR tracer ignores direction cosines,
# so the CT is first rewritten with an identity direction (ct_to_identity_mha.py).
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${FLUOREG_DATA:-$(pwd)/../shared/data}"
REPEATS="${REPEATS:-5}"
CT="$DATA/chest_ct.nii.gz"
[ -f "$CT" ] || { echo "no $CT: set FLUOREG_DATA to the shared data folder" >&2; exit 1; }
if ! command -v plastimatch >/dev/null; then
  echo "installing Debian's plastimatch..." >&2
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq plastimatch >/dev/null
fi
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
python3 bench/peers/ct_to_identity_mha.py "$CT" "$WORK/ct.mha"
cargo build --release -q -p fluoreg-cli

median() { sort -g | awk '{v[NR]=$1} END {print v[int((NR+1)/2)]}'; }

echo "| detector | threads | plastimatch exact (ms) | fluoreg siddon (ms) | ratio | fluoreg trilinear (ms) | ratio |"
echo "| --- | --- | --- | --- | --- | --- | --- |"
for size in 256 512; do
  for threads in 1 2; do
    pm=$(for _ in $(seq "$REPEATS"); do
      OMP_NUM_THREADS=$threads plastimatch drr --sad 850 --sid 1020 -r "$size $size" -z "384 384" \
        --nrm "0 -1 0" -i exact -t raw -O "$WORK/drr" -a 1 "$WORK/ct.mha" 2>&1 |
        awk '/I\/O time/ {io = $3} /Total time/ {printf "%.1f\n", ($3 - io) * 1000}'
    done | median)
    table=$(./target/release/fluoreg bench drr --volume "$CT" --repeats "$REPEATS" --threads "$threads" \
      --detector "$size" --defaults)
    siddon=$(echo "$table" | awk -F'|' '$3 == " siddon " {gsub(/ /, "", $5); print $5}')
    trilinear=$(echo "$table" | awk -F'|' '$3 == " trilinear " {gsub(/ /, "", $5); print $5}')
    awk -v n="$size" -v t="$threads" -v p="$pm" -v s="$siddon" -v l="$trilinear" \
      'BEGIN {printf "| %d^2 | %d | %.1f | %.1f | %.2f | %.1f | %.2f |\n", n, t, p, s, s / p, l, l / p}'
  done
done

# Accuracy, pixel by pixel: plastimatch's exact DRR against fluoreg's two renderers, same
# geometry, same HU rule (mu_water 0.022 /mm, air at or below -800 HU: plastimatch's).
echo
echo "pixel-wise, 256 x 256, against plastimatch exact:"
plastimatch drr --sad 850 --sid 1020 -r "256 256" -z "384 384" --nrm "0 -1 0" -i exact -t pfm \
  -O "$WORK/drr" -a 1 "$WORK/ct.mha" >/dev/null 2>&1
for renderer in siddon trilinear; do
  ./target/release/fluoreg drr --volume "$CT" --mu-water 0.022 --min-hu -800 --renderer "$renderer" \
    --detector-px 256 --pixel-mm 1.5 --out "$WORK/fluoreg_$renderer.mha" >/dev/null
done
python3 bench/peers/compare_drr.py "$WORK/drr0000.pfm" "$WORK/fluoreg_siddon.mha" "$WORK/fluoreg_trilinear.mha" |
  sed "s|$WORK/||"
