#!/usr/bin/env bash
# Session 4, one device call for both: call1.sh without the GPU evaluation (the final state
# comes back for evaluation on the CPU), then the N = 1024 program of call2.sh.
set -u
BUDGET=${BUDGET:-300} EVAL=0 bash experiments/gpu_s4/call1.sh
SPECS=${SPECS:-1024:256} SECS=${SECS:-110} bash experiments/gpu_s4/call2.sh
