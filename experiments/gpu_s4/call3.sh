#!/usr/bin/env bash
# Session 4, device call 3: (a) batch 1024 at N = 1024 (same variants as call 2);
# (b) sweep throughput of the small agent with 1, 8 and 32 agents in one program.
set -u
export PYTHONUNBUFFERED=1
SPECS=1024:1024 SEEDS="0 1" ITERS=1000 SECS=${SECS:-150} bash experiments/gpu_s4/call2.sh
bash experiments/gpu_s4/throughput.sh
