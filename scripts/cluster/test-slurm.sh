#!/usr/bin/env bash
# The cluster recipe under a real SLURM, as a user follows the README: submitted from a folder
# outside the repository with the binary given once (FLUOREG), one task cancelled part-way and
# resubmitted alone (--shards), one finished task requeued (it resumes, adds nothing and
# appends to its log), then the merge: its runs must equal one process's run of the same
# experiment. Needs sbatch, squeue, scancel, scontrol and a running SLURM (Debian's slurm-wlm
# with one node on localhost will do: README, "Experiments on a cluster").
# Usage: FLUOREG_SLURM_TEST=1 scripts/cluster/test-slurm.sh   (cargo test runs it when the
# variable is set: `FLUOREG_SLURM_TEST=1 cargo test --release -p fluoreg-cli -- --ignored slurm`)
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
export FLUOREG=${FLUOREG:-$repo/target/release/fluoreg}
[ -x "$FLUOREG" ] || { echo "test-slurm: build first (cargo build --release)" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
flags=(--runs 6 --seed 3 --phantom-dims 40 --detector-px 64 --levels 2 --optimizers mrf,simplex)
wait_for() {
    while [ -n "$(squeue -h -j "$1" 2>/dev/null)" ]; do sleep 1; done
}
job=$(sbatch --parsable --array=1-3 "$repo/scripts/cluster/experiment.sbatch" out two-view "${flags[@]}")
job=${job%%;*}
# Cancel task 2 as soon as it runs, then resubmit it alone: SLURM's array count is then 1.
for _ in $(seq 1 120); do
    state=$(squeue -h -j "${job}_2" -o %T 2>/dev/null || true)
    [ "$state" = RUNNING ] && break
    [ -z "$state" ] && break
    sleep 0.5
done
scancel "${job}_2" || true
wait_for "$job"
again=$(sbatch --parsable --array=2 "$repo/scripts/cluster/experiment.sbatch" --shards 3 out two-view "${flags[@]}")
wait_for "${again%%;*}"
# Requeue a finished task: it resumes, adds nothing, and its log keeps both runs.
scontrol requeue "${job}_3"
sleep 2
wait_for "$job"
runs_3=$(wc -l < out/shard-3/runs.jsonl)
starts=$(grep -c "experiment.sbatch: shard 3 of 3" "fluoreg-experiment-${job}_3.log")
[ "$starts" -ge 2 ] || { echo "test-slurm: task 3's log was not appended ($starts start(s))" >&2; exit 1; }
"$FLUOREG" experiment merge out/shard-1 out/shard-2 out/shard-3 --out merged > /dev/null
"$FLUOREG" experiment two-view "${flags[@]}" --out single > /dev/null 2>&1
python3 - merged/runs.jsonl single/runs.jsonl <<'PY'
import json, sys
def runs(path):
    out = []
    for line in open(path):
        r = json.loads(line)
        r.pop("wall_s", None)
        if r.get("confidence"):
            r["confidence"].pop("wall_s", None)
        out.append(r)
    return sorted(out, key=lambda r: (r["run"], r["optimizer"]))
merged, single = runs(sys.argv[1]), runs(sys.argv[2])
assert len(merged) == len(single) == 12, (len(merged), len(single))
assert merged == single, "the merged shards differ from one process's runs"
PY
echo "test-slurm: 3 shards under SLURM (task 2 cancelled and resubmitted alone, task 3 requeued: $runs_3 runs kept, log appended) merge into one process's 12 runs"
