"""Height samples for the critic: ``sample_heights`` on an 11 x 11 grid, per call, against MuJoCo
rays.

For each climbing terrain, an 11 x 11 grid (1.0 m x 1.0 m, 0.1 m spacing) around a moving point is
sampled per call, as the environment does each control step. Peer: ``mujoco.mj_ray`` downward from 3
m on the composed scene (terrain geoms and floor, no robot), one call per ray, on the same points.
Printed: microseconds per grid for both, their ratio, and the largest height difference.

Run: ``OMP_NUM_THREADS=1 python benchmarks/heights_speed.py``
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from meshmimic_envs import assets
from meshmimic_envs.terrain import Terrain, compose_scene, height_grid, sample_heights


def main() -> None:
    rng = np.random.default_rng(0)
    calls = 2000
    print(
        f"{'scene':<18} {'ours_us/grid':>13} {'mj_ray_us/grid':>15} {'ratio':>7} {'max_diff_m':>11}"
    )
    for i in range(5):
        t = Terrain.from_mesh_files(assets.climb_box_files(i))
        lo, hi = t.ground_area(0.0)
        centres = rng.uniform(lo, hi, (calls, 2))
        grids = [
            height_grid(c, (1.0, 1.0), (11, 11), yaw=float(rng.uniform(-np.pi, np.pi)))
            for c in centres
        ]
        t0 = time.perf_counter()
        ours = [sample_heights(t, g) for g in grids]
        dt_ours = (time.perf_counter() - t0) / calls
        model = compose_scene(t, robot=False).compile()
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        geomid = np.zeros(1, np.int32)
        down = np.array([0.0, 0.0, -1.0])
        n_peer = 200
        t0 = time.perf_counter()
        peer = []
        for g in grids[:n_peer]:
            h = np.empty(len(g))
            for k, (x, y) in enumerate(g):
                dist = mujoco.mj_ray(model, data, np.array([x, y, 3.0]), down, None, 1, -1, geomid)
                h[k] = 3.0 - dist if dist >= 0 else -np.inf
            peer.append(h)
        dt_peer = (time.perf_counter() - t0) / n_peer
        diff = max(float(np.abs(a - b).max()) for a, b in zip(ours[:n_peer], peer, strict=True))
        print(
            f"{t.name:<18} {dt_ours * 1e6:>13.1f} {dt_peer * 1e6:>15.1f} {dt_peer / dt_ours:>7.1f} "
            f"{diff:>11.2e}"
        )


if __name__ == "__main__":
    main()
