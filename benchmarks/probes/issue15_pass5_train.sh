#!/bin/bash
# The issue-15 fifth pass's training figures (docs/benchmarks.md): benchmarks/train_throughput.py of
# an older checkout (OLD) and of this checkout, alternated R times (default 2), one round each.
# Usage: bash benchmarks/probes/issue15_pass5_train.sh /tmp/core_old [R]
set -euo pipefail
OLD=${1:?usage: issue15_pass5_train.sh OLD_CHECKOUT [ROUNDS]}
R=${2:-2}
NEW=$PWD
export OMP_NUM_THREADS=1 MESHMIMIC_DATASETS=${MESHMIMIC_DATASETS:-$NEW/datasets}
for r in $(seq 1 "$R"); do
  for side in old new; do
    if [ "$side" = old ]; then D=$OLD; else D=$NEW; fi
    echo "== $side round $r load $(cut -d' ' -f1 /proc/loadavg) $(date -u +%H:%M)"
    (cd "$D" && PYTHONPATH=$D nice -n 10 python benchmarks/train_throughput.py --scene CB2 \
      --timesteps 4096 --rounds 1 --paths subproc,batched)
  done
done
