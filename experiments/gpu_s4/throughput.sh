#!/usr/bin/env bash
# Sweep throughput of the small agent: 1, 8 and 32 agents (AGENTS) in one program each.
set -u
export PYTHONUNBUFFERED=1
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
