"""Exact terrain SDF speed: our vectorised primitive SDF against trimesh on the same points.

Scenes: each climbing sequence's terrain (boxes, sequence 4 with its tilted ramp, plus the ground),
and a procedural one with a convex wedge ramp (exact point-triangle path). Points are uniform in the
terrain's bounds padded by 0.5 m. Ours: ``Terrain.sdf`` (distance and gradient) on one core. Peer:
``trimesh.proximity.signed_distance`` on the union mesh (distance only, no ground, sign flipped), on
a subset (it is much slower), extrapolated per point. Also printed: the largest difference between
the two outside the solids (without the ground), where the union's minimum is exact.

Run: ``OMP_NUM_THREADS=1 python benchmarks/sdf_speed.py`` (goal: >= 1e6 points/s for the
primitives).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh

from meshmimic_envs import assets
from meshmimic_envs.terrain import Terrain, ramp, steps


def _best_time(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--peer-points", type=int, default=20_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    scenes = [Terrain.from_mesh_files(assets.climb_box_files(i)) for i in range(5)]
    scenes.append(
        Terrain(
            name="steps+wedge",
            boxes=steps(num_steps=4, rise=0.15, run=0.3, width=1.0),
            meshes=(ramp(start_xy=(0, 1.5), length=2.0, width=1.0, height=0.5),),
        )
    )
    print(
        f"{'scene':<18} {'solids':>6} {'ours_pts/s':>12} {'trimesh_pts/s':>14} {'ratio':>8} "
        f"{'max_diff_m':>11}"
    )
    for t in scenes:
        lo, hi = t.bounds()
        lo, hi = lo - 0.5, hi + 0.5
        pts = rng.uniform(lo, hi, (args.points, 3))
        ours = _best_time(lambda p=pts, t=t: t.sdf(p), args.repeat)
        sub = pts[: args.peer_points]
        mesh = t.mesh()
        t0 = time.perf_counter()
        ref = -trimesh.proximity.signed_distance(mesh, sub)
        peer = time.perf_counter() - t0
        no_ground = Terrain(name="x", boxes=t.boxes, meshes=t.meshes, ground=False)
        d, _ = no_ground.sdf(sub)
        outside = (
            ref > 0.0
        )  # min over solids is exact outside the union (inside overlaps it is a bound)
        diff = float(np.abs(d - ref)[outside].max())
        ours_rate, peer_rate = args.points / ours, len(sub) / peer
        print(
            f"{t.name:<18} {len(t.boxes) + len(t.meshes):>6} {ours_rate:>12.3e} {peer_rate:>14.3e} "
            f"{ours_rate / peer_rate:>8.0f} {diff:>11.2e}"
        )


if __name__ == "__main__":
    main()
