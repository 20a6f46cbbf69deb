#!/usr/bin/env bash
# geolam_lam train under mpirun with 2 ranks: it trains, and a job killed
# with SIGKILL (every rank at once, as a lost allocation would) and resumed
# with --resume auto ends with the bytes of an uninterrupted 2-rank run.
#
#   lam_two_ranks.sh GEOLAM_DATA GEOLAM_PRETRAIN_GFM GEOLAM_LAM MPIEXEC WORK_DIR
set -euo pipefail
data_bin=$1 gfm_bin=$2 lam_bin=$3 mpiexec=$4 work=$5
rm -rf "$work"
mkdir -p "$work"
cd "$work"
fail() { echo "lam_two_ranks: $*" >&2; exit 1; }

"$data_bin" generate --out world --human 8 --robot 0 --size 96 --seed 5 --threads 1 >/dev/null 2>&1 ||
  fail "geolam_data generate failed"
"$gfm_bin" --preset tiny --steps 2 --threads 1 --out gfm.safetensors >/dev/null 2>&1 || fail "geolam_pretrain_gfm failed"

# Each rank draws 4 clips a step: a global batch of 8. No tokens: L_pixel alone.
train() {
  "$mpiexec" -np 2 "$lam_bin" train --data world --gfm gfm.safetensors --preset tiny --steps 16 --batch 4 \
    --threads 1 --checkpoint-every 4 --keep-checkpoints 5 --no-progress --eval-clips 4 "$@"
}
train --out whole > whole.log 2>&1 || { cat whole.log >&2; fail "the uninterrupted 2-rank run failed"; }
grep -q "16 steps of 8 clips" whole.log || { cat whole.log >&2; fail "the run does not say its global batch"; }
grep -q "2 ranks; over 16 steps the gradient all-reduces" whole.log || { cat whole.log >&2; fail "no all-reduce summary"; }
[ "$(grep -c "steps in" whole.log)" = 1 ] || { cat whole.log >&2; fail "rank 1 printed too (only rank 0 does)"; }

# Killed once a checkpoint past step 0 is in place, then resumed.
train --out parts > parts.log 2>&1 &
job=$!
for _ in $(seq 1 600); do
  ls parts/checkpoints/checkpoint-00000000[48].safetensors >/dev/null 2>&1 && break
  kill -0 "$job" 2>/dev/null || break
  sleep 0.05
done
pkill -KILL -f "$lam_bin train --data world" || true
kill -KILL "$job" 2>/dev/null || true
wait "$job" 2>/dev/null || true
ls parts/checkpoints/*.safetensors >/dev/null 2>&1 || fail "no checkpoint before the kill"
[ ! -f parts/encoder.safetensors ] || fail "the job finished before it could be killed"
train --out parts --resume auto > resume.log 2>&1 || { cat resume.log >&2; fail "the resumed run failed"; }
grep -q "resumed from" resume.log || { cat resume.log >&2; fail "the rerun did not resume"; }
cmp whole/encoder.safetensors parts/encoder.safetensors ||
  fail "the resumed 2-rank run's encoder differs from the uninterrupted one's"
echo "lam_two_ranks: a 2-rank run killed at $(grep -o "resumed from '[^']*' at step [0-9]*" resume.log | grep -o "[0-9]*$") and resumed equals the uninterrupted one, byte for byte"
