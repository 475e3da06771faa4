#!/usr/bin/env bash
# Registrations from case files with two 256 x 256 views, as a user runs them: `fluoreg
# simulate` writes the views and case.toml, `fluoreg register` registers it with the MRF and
# the simplex. Prints one line per registration (CT, targets, case, optimiser, wall time from
# result.json, DRRs, final TRE) and the medians.
#
#   bench/speed/registration.sh CT [CT...]      (default: $FLUOREG_DATA/chest_ct.nii.gz)
#
# FLUOREG: the binary (default target/release/fluoreg); OUT: a scratch folder (default a
# temporary one); TARGETS: "processed line-integral" by default. A 3 mm copy of the chest CT,
# the held-out kind: python3 bench/speed/resample_ct.py chest_ct.nii.gz chest3mm.nii.gz 3.
set -euo pipefail
here="$(cd "$(dirname "$0")/../.." && pwd)"
fluoreg="${FLUOREG:-$here/target/release/fluoreg}"
out="${OUT:-$(mktemp -d)}"
mkdir -p "$out"
targets="${TARGETS:-processed line-integral}"
[ $# -gt 0 ] || set -- "${FLUOREG_DATA:?set FLUOREG_DATA or name a CT}/chest_ct.nii.gz"
# Three true poses (mm, degrees); each registration starts at zero, 5-8 mm mTRE away.
poses=("3,-4,2,2,-1.5,1" "-2,3,-3,-1,2,-2" "4,2,-2,1.5,1,-1.5")
rows="$out/rows.txt"
: > "$rows"
for ct in "$@"; do
    for kind in $targets; do
        for i in "${!poses[@]}"; do
            case_dir="$out/$(basename "$ct" | cut -d. -f1)-$kind-$i"
            "$fluoreg" simulate --volume "$ct" --pose "${poses[$i]}" --xray-output "$kind" \
                --seed "$((i + 1))" --out "$case_dir" > /dev/null
            for optimizer in mrf simplex; do
                { cat "$case_dir/case.toml"; printf '\n[method]\noptimizer = "%s"\n' "$optimizer"; } \
                    > "$case_dir/case-$optimizer.toml"
                "$fluoreg" register "$case_dir/case-$optimizer.toml" --out "$case_dir/$optimizer" > /dev/null 2>&1
                python3 - "$case_dir/$optimizer/result.json" "$(basename "$ct")" "$kind" "$i" "$optimizer" >> "$rows" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))["result"]
print(*sys.argv[2:], f"{r['wall_s']:.2f}", r["drr_count"], f"{r['final_tre_mm']:.3f}", r["confidence"]["verdict"])
PY
                tail -n 1 "$rows"
            done
        done
    done
done
python3 - "$rows" <<'PY'
import statistics, sys
rows = [l.split() for l in open(sys.argv[1])]
for key in sorted({(r[0], r[1], r[3]) for r in rows}):
    sel = [r for r in rows if (r[0], r[1], r[3]) == key]
    t = statistics.median(float(r[4]) for r in sel)
    tre = statistics.mean(float(r[6]) for r in sel)
    print(f"median {key[0]} {key[1]} {key[2]}: {t:.2f} s, mean TRE {tre:.3f} mm over {len(sel)}")
PY
