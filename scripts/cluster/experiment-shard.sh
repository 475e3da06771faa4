#!/usr/bin/env bash
# One shard of a fluoreg experiment outside SLURM (GNU parallel, a loop): the job array's
# script run directly, with the same arguments and variables (see experiment.sbatch).
#   parallel -j 4 SLURM_ARRAY_TASK_ID={} SHARDS=4 scripts/cluster/experiment-shard.sh \
#       results/chest two-view --runs 400 ::: 1 2 3 4
exec bash "$(dirname "$0")/experiment.sbatch" "$@"
