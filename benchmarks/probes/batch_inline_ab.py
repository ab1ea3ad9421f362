"""Raw threaded mj_step x4 of 16 robots (2 threads): pool.map over both chunks vs the calling
thread running chunk 0, alternated blocks, per-step wall medians."""

import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from meshmimic_envs.envs.vector import MeshMimicVectorEnv

venv = MeshMimicVectorEnv(16, scene="CB2", threads=2)
venv.reset(seed=0)
for _ in range(5):
    venv.step(np.zeros((16, 29)))
models = [e.model for e in venv.envs]
datas = [e.data for e in venv.envs]
start = [mujoco.MjData(m) for m in models]
for s, d, m in zip(start, datas, models, strict=False):
    mujoco.mj_copyData(s, m, d)
chunks = [list(range(0, 16, 2)), list(range(1, 16, 2))]
pool2, pool1 = ThreadPoolExecutor(2), ThreadPoolExecutor(1)


def run(chunk):
    for i in chunk:
        mujoco.mj_step(models[i], datas[i], 4)


def both():
    list(pool2.map(run, chunks))


def inline():
    f = pool1.submit(run, chunks[1])
    run(chunks[0])
    f.result()


res = {"pool.map": [], "inline": []}
for rep in range(30):
    for name, fn in (
        (("pool.map", both), ("inline", inline))
        if rep % 2 == 0
        else (("inline", inline), ("pool.map", both))
    ):
        for _k in range(10):
            for s, d, m in zip(start, datas, models, strict=False):
                mujoco.mj_copyData(d, m, s)
            t = time.perf_counter()
            fn()
            res[name].append(time.perf_counter() - t)
for name, v in res.items():
    print(
        f"{name:9s} median {1e3 * statistics.median(v):.2f} ms a step of 16 robots, "
        f"{16 / statistics.median(v):.0f} robot steps/s"
    )
