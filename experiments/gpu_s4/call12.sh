#!/usr/bin/env bash
# Session 4, one device call for both: time_to_accuracy.py with the gpu preset (its final
# state comes back for evaluation on the CPU), then the N = 1024 program of call2.sh.
set -u
export PYTHONUNBUFFERED=1 TQDM_MININTERVAL=30
python3 experiments/time_to_accuracy.py --preset gpu --budget-s "${BUDGET:-300}" \
  --run-dir /tmp/tta_gpu --out "$OUT/tta_gpu.json" > "$OUT/tta_gpu.log" 2>&1
tar -C /tmp/tta_gpu -czf "$OUT/tta_gpu_run.tgz" --exclude=state .
tail -8 "$OUT/tta_gpu.log"
SPECS=${SPECS:-1024:256} SECS=${SECS:-110} bash experiments/gpu_s4/call2.sh
