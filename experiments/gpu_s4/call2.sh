#!/usr/bin/env bash
# Session 4, device call 2: N (and the batch at large N) at a fixed small agent (3 x 64,
# n_g = 2), the preset's learning rates (1e-3) and 3e-4 for actor and critic, one vmapped program
# per N:BATCH spec.
set -u
export PYTHONUNBUFFERED=1
for spec in ${SPECS:-1024:256 1024:1024}; do
  n=${spec%%:*}; b=${spec#*:}
  python3 experiments/sweep.py --preset gpu --num-envs "$n" --batch-size "$b" \
    --total-env-steps 2000000000 --iters-per-chunk "${ITERS:-500}" --seeds ${SEEDS:-0} \
    --max-seconds "${SECS:-120}" \
    --variant base --variant "lr3e-4:lr_critic=3e-4,lr_actor=3e-4" \
    --out "$OUT/study_n${n}_b$b" > "$OUT/study_n${n}_b$b.log" 2>&1
  tail -12 "$OUT/study_n${n}_b$b.log"
done
