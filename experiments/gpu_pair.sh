#!/usr/bin/env bash
# Two training runs side by side on one GPU, each evaluated on the 1000- and 20-pair
# protocols; what a `device` call brings back lands in $OUT (8 files at most).
#   experiments/gpu_pair.sh SECONDS "NAME1 ARGS..." "NAME2 ARGS..."
set -u
secs=$1; shift
export PYTHONUNBUFFERED=1 TQDM_MININTERVAL=30 XLA_PYTHON_CLIENT_MEM_FRACTION=0.4
for spec in "$@"; do
  name=${spec%% *}; args=${spec#* }
  (
    python3 -m bgcb_jax.train --preset gpu --run-dir /tmp/run_$name --max-seconds "$secs" \
      $args > "$OUT/log_$name.txt" 2>&1
    python3 -m bgcb_jax.eval /tmp/run_$name --pairs ${PAIRS:-1000 20} --out /tmp/ev_$name \
      >> "$OUT/log_$name.txt" 2>&1
    cp /tmp/ev_$name/results.json "$OUT/eval_$name.json"
    cat /tmp/run_$name/timing.jsonl >> "$OUT/log_$name.txt"
    cp /tmp/run_$name/metrics.jsonl "$OUT/metrics_$name.jsonl"
    step=$(ls /tmp/run_$name/checkpoints | sort -n | tail -1)
    tar -C /tmp/run_$name -czf "$OUT/policy_$name.tgz" --exclude=state config.json \
      "checkpoints/$step"
  ) &
done
wait
