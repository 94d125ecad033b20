#!/bin/bash
#SBATCH --job-name=flexsweep-example
#SBATCH --array=0-3
#SBATCH --output="/scratch/you/flexsweep-example/logs/%x-%A_%a.out"
#SBATCH --partition=compute
#SBATCH --time=00:10:00
#SBATCH --cpus-per-task=2
#
# Written by `sweep slurm`. Task K of this array runs shard K/4 of the study into
# $OUT/shards/K; merge.sbatch, submitted with --dependency=afterok:<this job's id>,
# merges the shards into $OUT. A failed task can be run again on its own with
# `sbatch --array=K array.sbatch`: the shard count is fixed here, not taken from
# SLURM_ARRAY_TASK_COUNT, so that it still runs shard K of 4.
set -euo pipefail

SWEEP='/path/to/flexsweep/target/release/sweep'
STUDY='/path/to/flexsweep/sweeps/slurm/example.toml'
OUT='/scratch/you/flexsweep-example'
TASKS=4

: "${SLURM_ARRAY_TASK_ID:?submit this script with sbatch, it is a job array}"
echo "shard $SLURM_ARRAY_TASK_ID/$TASKS of $STUDY on $(hostname)"
"$SWEEP" run "$STUDY" --shard "$SLURM_ARRAY_TASK_ID/$TASKS" --out "$OUT/shards/$SLURM_ARRAY_TASK_ID" --force --threads 2
