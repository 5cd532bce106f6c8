#!/usr/bin/env bash
# Session 4, device call 1: time_to_accuracy.py on one GPU with the gpu preset, then (unless
# EVAL=0; its final state comes back either way) the 1000- and 20-pair protocols.
set -u
export PYTHONUNBUFFERED=1 TQDM_MININTERVAL=30
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/tta_gpu.log"
python3 experiments/time_to_accuracy.py --preset gpu --budget-s "${BUDGET:-400}" \
  --run-dir /tmp/tta_gpu --out "$OUT/tta_gpu.json" >> "$OUT/tta_gpu.log" 2>&1
if [ "${EVAL:-1}" != 0 ]; then
  python3 -m bgcb_jax.eval /tmp/tta_gpu --pairs 1000 20 --out /tmp/ev_tta >> "$OUT/tta_gpu.log" 2>&1
  cp /tmp/ev_tta/results.json "$OUT/tta_gpu_eval.json"
fi
tar -C /tmp/tta_gpu -czf "$OUT/tta_gpu_run.tgz" --exclude=state .
tail -25 "$OUT/tta_gpu.log"
