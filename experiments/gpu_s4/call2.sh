#!/usr/bin/env bash
# Session 4, device call 2: N at a fixed small agent (3 x 64, n_g = 2, batch 256), two seeds,
# the preset's learning rates and 1e-3 for actor and critic, one vmapped program per N.
set -u
export PYTHONUNBUFFERED=1
for n in ${SIZES:-128 1024}; do
  python3 experiments/sweep.py --preset gpu --num-envs "$n" --total-env-steps 2000000000 \
    --iters-per-chunk "${ITERS:-1000}" --seeds 0 1 --max-seconds "${SECS:-150}" \
    --variant base --variant "lr1e-3:lr_critic=1e-3,lr_actor=1e-3" \
    --out "$OUT/study_n$n" > "$OUT/study_n$n.log" 2>&1
  tail -15 "$OUT/study_n$n.log"
done
