#!/usr/bin/env bash
# A sharded fluoreg experiment as a SLURM job array: one array task per shard.
#   sbatch --array=1-8 scripts/cluster/experiment.sbatch results/chest two-view \
#       --runs 400 --volume ct.nii.gz --optimizers mrf,simplex
#   # when every task has ended:
#   fluoreg experiment merge results/chest/shard-* --out results/chest/merged
# Array indices must run from 1 to N (the shard count is the array's task count).
# GNU parallel on one machine, the same shards:
#   parallel -j 4 SLURM_ARRAY_TASK_ID={} SHARDS=4 scripts/cluster/experiment-shard.sh \
#       results/chest two-view --runs 400 ::: 1 2 3 4
#SBATCH --job-name=fluoreg-experiment
#SBATCH --cpus-per-task=4
#SBATCH --time=04:00:00
#SBATCH --output=fluoreg-experiment-%A_%a.log
set -euo pipefail
here=$(dirname "$0")
# sbatch copies the script elsewhere; SLURM_SUBMIT_DIR is where it was submitted from.
[ -f "$here/experiment-shard.sh" ] || here="${SLURM_SUBMIT_DIR:-.}/scripts/cluster"
exec bash "$here/experiment-shard.sh" "$@"
