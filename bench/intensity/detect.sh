#!/usr/bin/env bash
# Registration of images that do not say what they hold (issue 38): 12 cases, 6 on each CT of
# the shared data (the chest NIfTI and the abdomen DICOM series), seeded true poses and starts
# of about 15-25 mm mTRE, AP + lateral. Per case three kinds of 16-bit PNG without any
# statement and a case file without `intensity` keys or masks (what a user brings):
#   peer  processed radiographs by bench/peers/realistic_peer.py's chain (not the simulator's),
#   li    line integrals (`fluoreg simulate --drr-noise 0`, rescaled to 16 bits),
#   raw   detector counts (`fluoreg simulate --xray-output raw`),
# each registered by the MRF and the simplex without the key and with it (the model stated).
# Prints one line per registration and a summary per kind, method and key.
# Usage: FLUOREG_DATA=../shared/data bench/intensity/detect.sh   (numpy, SimpleITK)
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${FLUOREG_DATA:-$(pwd)/../shared/data}"
cargo build --release -q -p fluoreg-cli
F="$(pwd)/target/release/fluoreg"
WORK="${KEEP:-$(mktemp -d)}"
OUT="$WORK/lines.txt"
: > "$OUT"
for k in $(seq 0 11); do
  if [ "$k" -lt 6 ]; then V="$DATA/chest_ct.nii.gz"; CT=chest; else V="$DATA/abdomen_ct_dicom"; CT=abdomen; fi
  read -r POSE START < <(python3 bench/intensity/poses.py "$k")
  for kind in peer li raw; do
    D="$WORK/case$k-$kind"
    rm -rf "$D"
    case $kind in
      peer|li) X="--drr-noise 0" ;;
      raw) X="--xray-output raw --photons-per-pixel 20000" ;;
    esac
    # shellcheck disable=SC2086
    "$F" simulate --volume "$V" $X --pose "$POSE" --start "$START" --seed "$((k + 1))" --out "$D" > /dev/null
    if [ "$kind" = peer ]; then
      python3 bench/intensity/peer_process.py "$D" "$((k + 1))"
      MODEL=processed
    else
      python3 bench/intensity/plain_png.py "$D"
      MODEL=$([ "$kind" = li ] && echo line-integral || echo raw)
    fi
    sed "s/^image = \(.*\)$/image = \1\nintensity = \"$MODEL\"/" "$D/plain.toml" > "$D/stated.toml"
    for key in plain stated; do
      for optimizer in mrf simplex; do
        sed "s/^# \[method\].*/[method]\noptimizer = \"$optimizer\"/" "$D/$key.toml" > "$D/run.toml"
        grep -q "^optimizer = \"$optimizer\"" "$D/run.toml" || printf '\n[method]\noptimizer = "%s"\n' "$optimizer" >> "$D/run.toml"
        "$F" register "$D/run.toml" --out "$D/result-$key-$optimizer" > /dev/null 2>&1
        python3 -c "import json,sys; j=json.load(open(sys.argv[1])); r=j['result']; print(sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5], sys.argv[6], f\"{r['initial_tre_mm']:.2f} {r['final_tre_mm']:.3f} {r['confidence']['verdict']}\", j['views'][0]['intensity'])" \
          "$D/result-$key-$optimizer/result.json" "$k" "$CT" "$kind" "$key" "$optimizer" | tee -a "$OUT"
      done
    done
  done
done
python3 bench/intensity/summary.py "$OUT"
