#!/bin/bash
# The issue-15 fifth pass's env figures (docs/benchmarks.md): benchmarks/env_step.py of an older
# checkout (OLD, e.g. `git -C /work/main archive 3f96fbd | tar -x -C /tmp/core_old`) and of this
# checkout, alternated R times (default 2); each side runs its own copy of env_step.py.
# Usage: bash benchmarks/probes/issue15_pass5.sh /tmp/core_old [R]
set -euo pipefail
OLD=${1:?usage: issue15_pass5.sh OLD_CHECKOUT [ROUNDS]}
R=${2:-2}
NEW=$PWD
export OMP_NUM_THREADS=1 MESHMIMIC_DATASETS=${MESHMIMIC_DATASETS:-$NEW/datasets}
for r in $(seq 1 "$R"); do
  for side in old new; do
    if [ "$side" = old ]; then D=$OLD; else D=$NEW; fi
    echo "== $side round $r load $(cut -d' ' -f1 /proc/loadavg) $(date -u +%H:%M)"
    (cd "$D" && PYTHONPATH=$D nice -n 10 python benchmarks/env_step.py --scene CB2 --no-vector \
      --steps 400 --rounds 3 --batch 1,4,16 --batch-steps 30)
  done
done
