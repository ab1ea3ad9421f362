"""Terrain fitting on the climbing scenes: noisy, outlier-ridden clouds -> fitted primitives.

For each climbing sequence (0-4) the true terrain is
``Terrain.from_mesh_files(climb_box_files(i))``. A cloud is sampled on its exposed surface (boxes
plus the ground within 1 m of them) at ``--density`` points/m^2, with Gaussian noise of ``--noise``
m per axis, and ``--outliers`` of the final cloud replaced by points uniform in the scene's bounding
box (0.3 m padding). Printed per scene:

- Chamfer distance (symmetric mean, m) between the exposed surfaces of the true and fitted solids
  (ground excluded; ``--samples`` each), and its sampling floor ``floor_m`` (the truth against a
  second sampling of itself);
- the top-height error: for each true solid, the median over its exposed top-face samples of
  ``|h_fit(x, y) - h_true(x, y)|``; the worst solid is shown;
- the number of true and fitted solids and the fit time.

Run: ``OMP_NUM_THREADS=1 python benchmarks/terrain_fit.py`` (expected: Chamfer <= 0.015 m and top
error <= 0.01 m for every scene).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from meshmimic_envs import assets
from meshmimic_envs.terrain import Terrain, chamfer_distance, fit_terrain, sample_heights
from meshmimic_envs.terrain.fit import FitCfg


def noisy_cloud(
    terrain: Terrain, *, density: float, noise: float, outliers: float, rng: np.random.Generator
) -> np.ndarray:
    """Noisy surface samples with a fraction ``outliers`` of uniform outliers, (N, 3) m."""
    area = sum(m.area for m in terrain.solid_meshes())
    lo, hi = terrain.ground_area()
    area += float(np.prod(hi - lo))
    n_total = int(density * area)
    n_out = int(outliers * n_total)
    pts = terrain.surface_points(n_total - n_out, rng=rng)
    pts = pts + rng.normal(scale=noise, size=pts.shape)
    b = terrain.bounds()
    box_lo = np.r_[lo, min(b[0, 2], 0.0)] - 0.3
    box_hi = np.r_[hi, b[1, 2]] + 0.3
    out = rng.uniform(box_lo, box_hi, size=(n_out, 3))
    cloud = np.concatenate([pts, out])
    return cloud[rng.permutation(len(cloud))]


def top_errors(truth: Terrain, fitted: Terrain, rng: np.random.Generator) -> list[float]:
    """Per true solid: median |h_fit - h_true| over its exposed top-face samples, m."""
    errors = []
    for solid in truth.solid_meshes():
        one = Terrain(name="one", meshes=(solid,), ground=False)
        pts, nrm = one.surface_points(4000, rng=rng, return_normals=True)
        pts = pts[(nrm[:, 2] > 0.5) & (pts[:, 2] > 0.01)]
        h_true = sample_heights(truth, pts[:, :2])
        exposed = np.abs(h_true - pts[:, 2]) < 1e-6  # not under another solid
        pts = pts[exposed]
        if len(pts) == 0:
            continue
        errors.append(float(np.median(np.abs(sample_heights(fitted, pts[:, :2]) - pts[:, 2]))))
    return errors


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--density", type=float, default=2000.0, help="points per m^2 of exposed surface"
    )
    ap.add_argument("--noise", type=float, default=0.02, help="Gaussian noise per axis, m")
    ap.add_argument("--outliers", type=float, default=0.10, help="fraction of outliers")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--samples",
        type=int,
        default=100_000,
        help="surface samples per side of the Chamfer distance",
    )
    ap.add_argument("--scenes", type=int, nargs="*", default=list(range(5)))
    ap.add_argument("--verbose", action="store_true", help="print the true and fitted solids")
    ap.add_argument("--save-clouds", help="folder to save each noisy cloud in (<scene>.npy)")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"noise {args.noise} m, outliers {args.outliers:.0%}, density {args.density:.0f} pts/m^2")
    print(
        f"{'scene':<18} {'points':>7} {'solids':>7} {'fitted':>7} {'chamfer_m':>10} "
        f"{'floor_m':>8} {'top_err_m':>10} {'fit_s':>6}"
    )
    worst_cd, worst_top = 0.0, 0.0
    for i in args.scenes:
        truth = Terrain.from_mesh_files(assets.climb_box_files(i))
        cloud = noisy_cloud(
            truth, density=args.density, noise=args.noise, outliers=args.outliers, rng=rng
        )
        if args.save_clouds:
            Path(args.save_clouds).mkdir(parents=True, exist_ok=True)
            np.save(Path(args.save_clouds) / f"{truth.name}.npy", cloud)
        t0 = time.perf_counter()
        fitted = fit_terrain(cloud, cfg=FitCfg(name=f"fit_{truth.name}", noise=args.noise))
        dt = time.perf_counter() - t0
        a = truth.surface_points(args.samples, rng=rng, ground=False)
        b = fitted.surface_points(args.samples, rng=rng, ground=False)
        cd = chamfer_distance(a, b)
        floor = chamfer_distance(a, truth.surface_points(args.samples, rng=rng, ground=False))
        top = max(top_errors(truth, fitted, rng))
        worst_cd, worst_top = max(worst_cd, cd), max(worst_top, top)
        if args.verbose:
            for tag, t in (("true", truth), ("fit", fitted)):
                for b in t.boxes:
                    print(
                        f"  {tag} box c={np.round(b.center, 3)} h={np.round(b.half_extents, 3)} "
                        f"yaw={b.yaw:.3f}"
                    )
                for m in t.meshes:
                    print(f"  {tag} solid bounds={np.round(m.bounds, 3).tolist()}")
        n_true = len(truth.boxes) + len(truth.meshes)
        n_fit = len(fitted.boxes) + len(fitted.meshes)
        print(
            f"{truth.name:<18} {len(cloud):>7} {n_true:>7} {n_fit:>7} {cd:>10.4f} {floor:>8.4f} "
            f"{top:>10.4f} "
            f"{dt:>6.2f}"
        )
    ok = worst_cd <= 0.015 and worst_top <= 0.01
    print(
        f"worst chamfer {worst_cd:.4f} m (goal 0.015), worst top-height error {worst_top:.4f} m "
        f"(goal 0.010): {'PASS' if ok else 'FAIL'}"
    )


if __name__ == "__main__":
    main()
