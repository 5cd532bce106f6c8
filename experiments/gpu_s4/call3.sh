#!/usr/bin/env bash
# Session 4, device call 3: (a) batch 1024 at N = 1024 (same variants as call 2);
# (b) sweep throughput of the small agent with 1, 8 and 32 agents in one program.
set -u
export PYTHONUNBUFFERED=1
python3 experiments/sweep.py --preset gpu --num-envs 1024 --batch-size 1024 \
  --total-env-steps 2000000000 --iters-per-chunk "${ITERS:-1000}" --seeds 0 1 \
  --max-seconds "${SECS:-150}" --variant base --variant "lr1e-3:lr_critic=1e-3,lr_actor=1e-3" \
  --out "$OUT/study_n1024_b1024" > "$OUT/study_n1024_b1024.log" 2>&1
tail -15 "$OUT/study_n1024_b1024.log"
for k in ${AGENTS:-1 8 32}; do
  python3 experiments/sweep.py --preset gpu --seeds $(seq 0 $((k - 1))) --variant base \
    --iters-per-chunk 500 --total-env-steps 48000 --out "/tmp/thr_$k" > "/tmp/thr_$k.log" 2>&1
  echo "agents $k"; tail -4 "/tmp/thr_$k.log"
done
python3 - <<'PY' > "$OUT/sweep_throughput.json"
import json, os
print(json.dumps({k: json.load(open(f"/tmp/thr_{k}.json"))["info"]
                  for k in os.environ.get("AGENTS", "1 8 32").split()}, indent=1))
PY
cat "$OUT/sweep_throughput.json" | head -60
