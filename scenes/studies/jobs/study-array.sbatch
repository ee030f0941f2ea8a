#!/usr/bin/env bash
# One shard of a flexloop study per task of a Slurm job array.
#
#   sbatch --array=0-3 study-array.sbatch STUDY.toml OUT_DIR
#
# runs the study in 4 shards: task K runs `flexloop study STUDY.toml --out OUT_DIR`, and the
# binary reads its shard from the array's environment (SLURM_ARRAY_TASK_ID less
# SLURM_ARRAY_TASK_MIN, of SLURM_ARRAY_TASK_COUNT), writing OUT_DIR/<kind>-shard-K-of-4.jsonl.
# Give the array as one contiguous range (0-3, or 1-4; a throttle such as 0-31%8 is fine, a step
# such as 0-7:2 is not). OUT_DIR must be on a file system every node sees, and exist (sbatch
# does not make the folder of --output). A task that is cut (preempted, timed out, requeued, or
# requeued with `scontrol requeue`) resumes from its runs already written. To run one shard
# again once Slurm has forgotten the array, name it: `sbatch study-array.sbatch STUDY.toml
# OUT_DIR K/N` (not `sbatch --array=K`: an array of one task is shard 0 of 1).
#
# Within a shard the runs use the task's CPUs: --cpus-per-task below, or given to sbatch, which
# overrides it (`sbatch --cpus-per-task=16 --array=0-3 …`); the task passes it on as --jobs.
# The binary is `flexloop` on the PATH, or $FLEXLOOP (sbatch exports the submitting shell's
# environment). Then merge with study-merge.sbatch, submitted to run after the array
# (`submit` beside this file does both).
#SBATCH --job-name=flexloop-study
#SBATCH --cpus-per-task=4
#SBATCH --output=flexloop-study-%A_%a.out
set -euo pipefail

usage="usage: sbatch --array=0-N-1 study-array.sbatch STUDY.toml OUT_DIR, or sbatch study-array.sbatch STUDY.toml OUT_DIR K/N"
study="${1:?$usage}"
out="${2:?$usage}"
flexloop="${FLEXLOOP:-flexloop}"
jobs="${SLURM_CPUS_PER_TASK:-1}"
if [ -n "${3:-}" ]; then
  shard=(--shard "$3")
  echo "study-array.sbatch: shard $3 (job ${SLURM_JOB_ID:-?}) on $(hostname -s), $jobs CPUs: $study -> $out"
elif [ -n "${SLURM_ARRAY_TASK_ID:-}" ]; then
  shard=()
  echo "study-array.sbatch: shard $((SLURM_ARRAY_TASK_ID - ${SLURM_ARRAY_TASK_MIN:-0})) of ${SLURM_ARRAY_TASK_COUNT:-?}" \
    "(job ${SLURM_ARRAY_JOB_ID:-?}_${SLURM_ARRAY_TASK_ID}) on $(hostname -s), $jobs CPUs: $study -> $out"
else
  echo "study-array.sbatch: not a task of a job array, and no K/N given: $usage" >&2
  exit 2
fi
exec "$flexloop" study "$study" --out "$out" --jobs "$jobs" "${shard[@]}"
