"""Memory and build time of the batched env: RSS growth of ``MeshMimicVectorEnv(N)`` after
building, a reset and 20 zero-action steps, with the number of distinct compiled models.

    OMP_NUM_THREADS=1 python benchmarks/env_memory.py [N] [--scene CB2] [--threads 2]

Run one N per process (RSS only grows); compare code versions with ``PYTHONPATH``. Since the
robots share one compiled model per worker thread (``envs/simulation.py``), N robots hold
``threads`` models (about 71 MB each for CB2) and N ``MjData``."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def rss_mb() -> float:
    """Resident set size of this process, MB (``/proc/self/status``)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    return float("nan")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("robots", type=int, nargs="?", default=16)
    p.add_argument("--scene", default="CB2")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    import meshmimic_envs.envs.tracking  # noqa: F401  (imports and the compiled kernel first)
    from meshmimic_envs.envs.vector import MeshMimicVectorEnv

    r0, t = rss_mb(), time.perf_counter()
    venv = MeshMimicVectorEnv(args.robots, scene=args.scene, threads=args.threads)
    build = time.perf_counter() - t
    venv.reset(seed=0)
    for _ in range(20):
        venv.step(np.zeros((args.robots, 29), np.float32))
    models = len({id(e.model) for e in venv.envs})
    print(
        f"N={args.robots}: build {build:.2f} s, RSS +{rss_mb() - r0:.0f} MB after reset and 20 "
        f"steps, distinct models {models}"
    )
    venv.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
