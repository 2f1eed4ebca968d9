#!/usr/bin/env bash
# One shard of a labelling run per Slurm array task: task I of an array of N labels shard I/N
# into OUT/NAME-shard-I-of-N (`labeler run --shard I/N`). Submit with scripts/slurm/submit.sh,
# which queues the merge after the whole array (--dependency=afterok).
#
#   LABELER   labeler binary on the nodes (default: labeler on PATH)
#   OUT       output folder on storage every node sees (default: out)
#   NAME      dataset name (default: dataset)
#   RUN_ARGS  further arguments of `labeler run`, e.g. "--recordings /data/rec --every 10m"
#
#SBATCH --job-name=labeler-shard
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --output=labeler-%A_%a.log
set -euo pipefail
: "${SLURM_ARRAY_TASK_ID:?not an array task: submit with sbatch --array=1-N (scripts/slurm/submit.sh)}"
# Shard numbers from 1 whatever the array's numbering (--array=0-7 or 1-8).
min=${SLURM_ARRAY_TASK_MIN:-1}
count=${SLURM_ARRAY_TASK_COUNT:-$(( ${SLURM_ARRAY_TASK_MAX:-$SLURM_ARRAY_TASK_ID} - min + 1 ))}
index=$(( SLURM_ARRAY_TASK_ID - min + 1 ))
labeler=${LABELER:-labeler}
# shellcheck disable=SC2086  # RUN_ARGS is a list of arguments
"$labeler" run --shard "$index/$count" --threads "${SLURM_CPUS_PER_TASK:-1}" \
  --out "${OUT:-out}" --name "${NAME:-dataset}" ${RUN_ARGS:-} || code=$?
code=${code:-0}
if [ "$code" -eq 3 ]; then
  # Finished with some data skipped (the partial manifest says what): the merge may go on.
  echo "labeler-shard $index/$count: finished, some data skipped (exit 3)" >&2
  exit 0
fi
exit "$code"
