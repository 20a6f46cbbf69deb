#!/usr/bin/env bash
# The `small` LAM step on 1 rank x 2 threads against 2 ranks x 1 thread, the
# same global batch of 32 clips, alternating, three times each: clips/s and
# (on 2 ranks) how long each rank waited for the gradient all-reduces after
# its backward, with one 25 MiB bucket and with 1 MiB buckets.
#
#   benchmarks/lam_ranks.sh BUILD_DIR DATA TOKENS GFM [WORK_DIR]
#   e.g. benchmarks/lam_ranks.sh build/release world world/tokens gfm_small.safetensors
# (the data of docs/geolam/data.md, "At the experiments' size"; the GFM from
# geolam_pretrain_gfm --preset small). Run it on a quiet machine.
set -euo pipefail
build=$1 data=$2 tokens=$3 gfm=$4 work=${5:-lam_ranks}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
unset OPENBLAS_CORETYPE OPENBLAS_L2_SIZE
lam=$build/examples/geolam_lam
args=(train --data "$data" --tokens "$tokens" --gfm "$gfm" --preset small --steps 40 --no-progress --eval-clips 0)
mkdir -p "$work"
for i in 1 2 3; do
  rm -rf "$work"/{1x2,2x1,2x1b}
  OMP_NUM_THREADS=2 "$lam" "${args[@]}" --batch 32 --threads 2 --out "$work/1x2" 2>&1 |
    grep -E "steps in|all-reduces" | sed "s/^/1x2 run $i: /"
  mpirun -np 2 --bind-to core -x OMP_NUM_THREADS=1 "$lam" "${args[@]}" --batch 16 --threads 1 --out "$work/2x1" 2>&1 |
    grep -E "steps in|all-reduces" | sed "s/^/2x1 25MiB run $i: /"
  mpirun -np 2 --bind-to core -x OMP_NUM_THREADS=1 "$lam" "${args[@]}" --batch 16 --threads 1 --bucket-mb 1 \
    --out "$work/2x1b" 2>&1 | grep -E "steps in|all-reduces" | sed "s/^/2x1 1MiB run $i: /"
done
