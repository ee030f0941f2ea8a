#!/usr/bin/env bash
# Merges a study's shards once its array job has finished, and writes the report.
#
#   sbatch --dependency=afterok:ARRAY_JOB_ID --kill-on-invalid-dep=yes study-merge.sbatch OUT_DIR [REPORT_DIR]
#
# runs `flexloop study merge OUT_DIR` (REPORT_DIR defaults to OUT_DIR): it checks that every
# shard is there once, of the same study and shard count, and writes OUT_DIR/<kind>.md, .json,
# .html and the figures — the same bytes as the study run unsharded. afterok starts it only if
# every task of the array succeeded; with --kill-on-invalid-dep=yes a failed task cancels it
# instead of leaving it pending (rerun that task, `sbatch --array=K study-array.sbatch …`, then
# this merge alone). The merge reads the study file the shards name; it takes one CPU.
#SBATCH --job-name=flexloop-study-merge
#SBATCH --cpus-per-task=1
#SBATCH --output=flexloop-study-merge-%j.out
set -euo pipefail

usage="usage: sbatch --dependency=afterok:ARRAY_JOB_ID study-merge.sbatch OUT_DIR [REPORT_DIR]"
out="${1:?$usage}"
report="${2:-$out}"
flexloop="${FLEXLOOP:-flexloop}"
echo "study-merge.sbatch: merging the shards in $out into $report (job ${SLURM_JOB_ID:-?} on $(hostname -s))"
exec "$flexloop" study merge "$out" --out "$report"
