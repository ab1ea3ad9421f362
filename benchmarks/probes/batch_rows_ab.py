"""Batched env step (16 robots, 2 threads): observations written into the batch's rows (new) vs
each robot's observation dict then np.stack (before), toggled in one process, alternated blocks
of 10 steps; per-step wall medians and CPU time a step."""

import statistics
import sys
import time

import numpy as np

from meshmimic_envs.envs.vector import MeshMimicVectorEnv

n = int(sys.argv[1]) if len(sys.argv) > 1 else 16
venv = MeshMimicVectorEnv(n, scene="CB2", threads=2)
venv.reset(seed=0)
rng = np.random.default_rng(0)
acts = (0.3 * rng.standard_normal((4000, n, 29))).astype(np.float32)
res = {True: [], False: []}
cpu = {True: 0.0, False: 0.0}
k = 0
for rep in range(24):
    for rows in (True, False) if rep % 2 == 0 else (False, True):
        venv._rows = rows
        for _ in range(10):
            t, c = time.perf_counter(), time.process_time()
            venv.step(acts[k % 4000])
            k += 1
            res[rows].append(time.perf_counter() - t)
            cpu[rows] += time.process_time() - c
for rows in (False, True):
    m = statistics.median(res[rows])
    print(
        f"{'rows' if rows else 'dict+stack':10s} median {1e3 * m:.2f} ms a step, "
        f"{n / m:.0f} robot steps/s, "
        f"CPU {1e3 * cpu[rows] / len(res[rows]):.2f} ms a step"
    )
print(
    f"ratio (dict+stack / rows): {statistics.median(res[False]) / statistics.median(res[True]):.3f}"
)
