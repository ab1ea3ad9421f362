"""Fitting planar terrain primitives to a noisy point cloud: planes -> polygons -> closed solids.

Method (``fit_terrain``):

1. Validation, then outlier removal: a point is an outlier when its distance to its
   ``outlier_k``-th neighbour exceeds ``outlier_ratio`` times the median of that distance (surface
   points are dense, scattered outliers sparse).
2. Normals by local PCA when not given (only their direction is used, not their sign).
3. Sequential RANSAC plane extraction (Schnabel et al., "Efficient RANSAC for point-cloud shape
   detection", 2007). Hypotheses per round: each seed point with its PCA normal, with a 3-point
   normal (two compatible points 0.2-0.6 m away), and with its gravity-aligned versions (horizontal,
   vertical). Inliers lie within ``plane_tol`` of the plane with a normal within ``normal_tol_deg``.
   The best few hypotheses are refined by iterated least squares (LO-RANSAC, Chum et al. 2003),
   snapped to horizontal/vertical when close, and ranked by MSAC quality; aligned planes win ties
   (``aligned_preference``). The winner is split into connected regions on a raster of its plane
   coordinates. Afterwards each region point goes to the nearby compatible plane closest to it.
4. Classification by tilt: horizontal regions are the ground (the lowest large one) or box tops
   (touching coplanar pieces merged); sloped ones are ramp faces; vertical ones are walls. Sloped
   points are re-fitted jointly: per slope orientation, the normal whose offset histogram has the
   sharpest one or two peaks (a face, or a slab's top and underside).
5. Closed solids: each top becomes a :class:`Box` from the ground up. Its yaw is the circular mean
   of ``4 * azimuth`` of its own walls' normals (else the minimum-area rectangle of its points);
   each of its four sides is the plane of a parallel wall at the top's edge when there is one (its
   own wall, or a taller neighbour's wall hiding part of it), else the top points' half-density edge
   (a uniform distribution blurred by Gaussian noise has half its plateau density at the edge). A
   sloped face becomes a rectangle (edges likewise, the downhill edge moved onto the ground where
   it meets it); two parallel ones close together are a slab (the convex hull of both rectangles),
   a lone one is a wedge down to the ground.

Every fitted region is also kept as a :class:`PlanarPolygon` (the convex hull of its inliers).
Limitations: tops are rectangles (an L-shaped top becomes its bounding rectangle); curved
surfaces are not modelled.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
from scipy.spatial import cKDTree

from meshmimic_envs.errors import InvalidTerrain
from meshmimic_envs.terrain.fit_cfg import FitCfg
from meshmimic_envs.terrain.normals import estimate_normals
from meshmimic_envs.terrain.planes import (
    _extent_in_plane,
    _merge_coplanar,
    _polygon,
    extract_planes,
    reassign,
    refit_sloped,
)
from meshmimic_envs.terrain.solids import _box_from_top, _ramp_solids, half_density_edges
from meshmimic_envs.terrain.terrain import Terrain

__all__ = ["FitCfg", "fit_terrain", "half_density_edges", "remove_outliers"]


def _validated(
    points: np.ndarray, normals: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None]:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidTerrain(f"fit_terrain: points must have shape (N, 3), got {p.shape}")
    if len(p) == 0:
        raise InvalidTerrain("fit_terrain: points is empty")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise InvalidTerrain(
            f"fit_terrain: points hold NaN or inf in {len(rows)} rows (first: "
            f"{rows[:5].tolist()}); drop them before fitting"
        )
    extent = p.max(axis=0) - p.min(axis=0)
    if np.sort(extent)[-2] < 1e-3 or np.linalg.matrix_rank(p - p.mean(axis=0), tol=1e-6) < 2:
        raise InvalidTerrain(
            f"fit_terrain: the points are degenerate (coincident or collinear; extent "
            f"{extent.round(4).tolist()} m)"
        )
    n = None
    if normals is not None:
        n = np.asarray(normals, dtype=np.float64)
        if n.shape != p.shape or not np.isfinite(n).all():
            raise InvalidTerrain(
                f"fit_terrain: normals must be finite with shape {p.shape}, got {n.shape}"
            )
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return p, n


def remove_outliers(points: np.ndarray, k: int = 12, ratio: float = 2.5) -> np.ndarray:
    """Boolean mask (N,) of the points kept (see step 1 of the module docstring)."""
    k = int(min(k, len(points) - 1))
    if k < 1:
        return np.ones(len(points), bool)
    dk = cKDTree(points).query(points, k=k + 1)[0][:, -1]
    return dk <= ratio * max(float(np.median(dk)), 1e-12)


def fit_terrain(
    points: np.ndarray, normals: np.ndarray | None = None, cfg: FitCfg | None = None
) -> Terrain:
    """Fit planar primitives and closed solids to a terrain point cloud (N, 3), m, z up.

    See the module docstring for the method. The result's ``planes`` are the fitted planar polygons,
    its ``boxes`` the box solids, its ``meshes`` the ramp solids; ``metadata["fit"]`` holds the
    settings and counts.

    Raises:
        InvalidTerrain: an empty, non-finite or degenerate cloud, too few points left after outlier
        removal, or no planar surface found.
    """
    cfg = cfg or FitCfg()
    p, n = _validated(points, normals)
    if len(p) < cfg.min_plane_points:
        raise InvalidTerrain(
            f"fit_terrain: {len(p)} points are too few (need >= {cfg.min_plane_points})"
        )
    keep = remove_outliers(p, cfg.outlier_k, cfg.outlier_ratio)
    p = p[keep]
    if len(p) < cfg.min_plane_points:
        raise InvalidTerrain(f"fit_terrain: only {len(p)} points left after outlier removal")
    n = n[keep] if n is not None else estimate_normals(p, k=cfg.normal_k)
    regions = reassign(p, n, extract_planes(p, n, cfg), cfg)
    if not regions:
        raise InvalidTerrain(
            "fit_terrain: no planar surface found (is the cloud in metres? try a larger "
            "FitCfg.noise)"
        )
    horizontal = _merge_coplanar([r for r in regions if r.tilt_deg() <= cfg.horizontal_deg], p, cfg)
    walls = [r for r in regions if r.tilt_deg() >= 90.0 - cfg.vertical_deg]
    sloped = refit_sloped(
        [
            r
            for r in regions
            if cfg.horizontal_deg < r.tilt_deg() <= cfg.max_slope_deg
            and min(_extent_in_plane(p[r.idx], r.normal)) >= cfg.min_ramp_width
        ],
        p,
        cfg,
    )
    ground_z = None
    if horizontal:
        largest = max(len(r.idx) for r in horizontal)
        big = [r for r in horizontal if len(r.idx) >= 0.2 * largest]
        ground_z = float(min(np.median(p[r.idx, 2]) for r in big))
    bottom = ground_z if ground_z is not None else float(p[:, 2].min())
    tops = [
        r
        for r in horizontal
        if np.median(p[r.idx, 2]) > bottom + cfg.min_box_height
        and min(_extent_in_plane(p[r.idx], r.normal)) >= cfg.min_top_width
    ]
    boxes = []
    for r in tops:
        try:
            boxes.append(_box_from_top(r, walls, p, bottom, cfg)[0])
        except InvalidTerrain:
            continue  # a degenerate top (no width): not a solid
    sloped = [
        r
        for r in sloped
        if np.median(p[r.idx, 2]) > bottom + cfg.min_box_height / 2
        and min(_extent_in_plane(p[r.idx], r.normal)) >= cfg.min_ramp_width
    ]
    ramps = _ramp_solids(sloped, walls, p, bottom, cfg)
    planes = [poly for r in regions if (poly := _polygon(p[r.idx], r.normal, r.offset)) is not None]
    ground = ground_z is not None and abs(ground_z) <= cfg.ground_tol
    meta = {
        "source": "fit_terrain",
        "fit": asdict(cfg),
        "num_points": int(len(keep)),
        "outliers_removed": int((~keep).sum()),
        "ground_height": ground_z,
        "regions": {
            "horizontal": len(horizontal),
            "walls": len(walls),
            "sloped": len(sloped),
            "other": len(regions) - len(horizontal) - len(walls) - len(sloped),
        },
    }
    return Terrain(
        name=cfg.name,
        boxes=tuple(boxes),
        planes=tuple(planes),
        ground=ground,
        meshes=tuple(ramps),
        metadata=meta,
    )
