#!/bin/bash
# The issue-15 third pass's end-of-pass figures (docs/benchmarks.md): env_step and train_throughput of
# this checkout against an older checkout of the package (OLD, e.g. `git worktree add /tmp/old 6fb98c4`).
# Usage: bash benchmarks/probes/issue15_pass3.sh /tmp/old
set -euo pipefail
OLD=${1:?usage: issue15_pass3.sh OLD_CHECKOUT}
export OMP_NUM_THREADS=1
echo "== new env_step $(date -u +%H:%M) load $(cut -d' ' -f1 /proc/loadavg)"
PYTHONPATH=$PWD python benchmarks/env_step.py --scene CB2 --no-vector --steps 300 --rounds 3 --batch 1,4,16,64 --batch-steps 30
echo "== old env_step $(date -u +%H:%M) load $(cut -d' ' -f1 /proc/loadavg)"
PYTHONPATH=$OLD python "$OLD/benchmarks/env_step.py" --scene CB2 --no-vector --steps 300 --rounds 3 --batch 1,4,16 --batch-steps 30
echo "== train_throughput $(date -u +%H:%M) load $(cut -d' ' -f1 /proc/loadavg)"
PYTHONPATH=$PWD python benchmarks/train_throughput.py --scene CB2 --timesteps 4096 --rounds 2 --paths subproc,batched-old-ppo,batched
