#!/usr/bin/env bash
# Submit a sharded labelling run to Slurm: an array of N shard tasks, then the merge once all
# of them succeeded.
#
#   scripts/slurm/submit.sh N [sbatch options...]
#   e.g. OUT=/shared/out NAME=week42 RUN_ARGS="--recordings /shared/rec --every 10m" \
#        scripts/slurm/submit.sh 64 --partition=cpu
set -euo pipefail
n=${1:?usage: submit.sh N [sbatch options...]}
shift
here=$(cd "$(dirname "$0")" && pwd)
array=$(sbatch --parsable --array="1-$n" --export=ALL "$@" "$here/label.sbatch")
array=${array%%;*}
merge=$(SHARDS=$n sbatch --parsable --dependency="afterok:$array" --export=ALL "$@" \
  "$here/merge.sbatch")
echo "array job $array ($n shards), merge job ${merge%%;*} after it"
