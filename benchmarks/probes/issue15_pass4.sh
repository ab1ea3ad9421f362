#!/bin/bash
# The issue-15 fourth pass's figures (docs/benchmarks.md): benchmarks/env_step.py of an older checkout
# of the package (OLD, e.g. `git archive ae0e1bf meshmimic_envs benchmarks | tar -x -C /tmp/old`) and of
# this checkout, alternated R times (default 3), then train_throughput of this checkout.
# Usage: bash benchmarks/probes/issue15_pass4.sh /tmp/old [R]
# (an OLD from before the batch table, f723fe0, needs the env_step arguments without --batch)
set -euo pipefail
OLD=${1:?usage: issue15_pass4.sh OLD_CHECKOUT [ROUNDS]}
R=${2:-3}
NEW=$PWD
export OMP_NUM_THREADS=1 MESHMIMIC_DATASETS=${MESHMIMIC_DATASETS:-$NEW/datasets}
for r in $(seq 1 "$R"); do
  for side in old new; do
    if [ "$side" = old ]; then D=$OLD; else D=$NEW; fi
    echo "== $side round $r load $(cut -d' ' -f1 /proc/loadavg) $(date -u +%H:%M)"
    (cd "$D" && PYTHONPATH=$D nice -n 10 python benchmarks/env_step.py --scene CB2 --no-vector \
      --steps 400 --rounds 3 --batch 1,4,16,64 --batch-steps 30)
  done
done
echo "== train_throughput $(date -u +%H:%M) load $(cut -d' ' -f1 /proc/loadavg)"
PYTHONPATH=$NEW nice -n 10 python benchmarks/train_throughput.py --scene CB2 --timesteps 4096 \
  --rounds 3 --paths subproc,batched,batched-n64,batched-t2
