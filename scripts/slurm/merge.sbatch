#!/usr/bin/env bash
# The merge of a sharded run's N partial datasets into OUT/NAME (`labeler merge`), queued by
# scripts/slurm/submit.sh after every array task succeeded.
#
#   LABELER, OUT, NAME  as for label.sbatch
#   SHARDS              the array's task count N
#
#SBATCH --job-name=labeler-merge
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=01:00:00
#SBATCH --output=labeler-merge-%j.log
set -euo pipefail
: "${SHARDS:?set SHARDS to the task count of the array}"
out=${OUT:-out}
name=${NAME:-dataset}
parts=()
for i in $(seq 1 "$SHARDS"); do
  parts+=("$out/$name-shard-$(printf "%0${#SHARDS}d" "$i")-of-$SHARDS")
done
"${LABELER:-labeler}" merge "${parts[@]}" --out "$out/$name"
