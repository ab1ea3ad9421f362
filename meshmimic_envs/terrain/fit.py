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

import math
from dataclasses import asdict, dataclass

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import ConvexHull, cKDTree

from meshmimic_envs.errors import InvalidTerrain
from meshmimic_envs.terrain.normals import estimate_normals
from meshmimic_envs.terrain.primitives import Box, PlanarPolygon, _canonical
from meshmimic_envs.terrain.terrain import Terrain


@dataclass(kw_only=True)
class FitCfg:
    """Settings of :func:`fit_terrain`."""

    name: str = "fitted"
    """Name of the fitted terrain."""
    noise: float = 0.02
    """Expected standard deviation of the points' noise, m (sets the plane tolerance)."""
    plane_tol: float | None = None
    """Inlier distance to a plane, m (default 2.5 * noise)."""
    normal_tol_deg: float = 25.0
    """Largest angle between a point's normal and its plane's normal, deg."""
    normal_k: int = 30
    """Neighbours used for PCA normals."""
    outlier_k: int = 12
    """Neighbour rank whose distance flags outliers."""
    outlier_ratio: float = 2.5
    """A point is an outlier if its outlier_k-th neighbour is farther than this times the median."""
    ransac_iterations: int = 200
    """Hypotheses per extracted plane."""
    aligned_preference: float = 0.7
    """A horizontal/vertical hypothesis wins if it scores this fraction of the best free one
    (a free plane through the edges of two tops at different heights can out-score each top)."""
    local_refinements: int = 4
    """Best free and best gravity-aligned hypotheses refined per plane (LO-RANSAC)."""
    ransac_subset: int = 3000
    """Points scored per hypothesis (a random subset of the remaining ones)."""
    min_plane_points: int = 80
    """Smallest planar region kept, points."""
    min_region_width: float = 0.05
    """Narrowest planar region kept (its 5-95% width across), m; rejects slivers along edges."""
    min_top_width: float = 0.15
    """Narrowest horizontal region made into a box top, m (narrower ones are edge slivers)."""
    min_ramp_width: float = 0.25
    """Narrowest sloped region made into a ramp, m (blurred edges between faces look sloped)."""
    max_planes: int = 40
    """Most planes extracted."""
    cluster_cell: float = 0.04
    """Raster cell for splitting a plane's inliers into connected regions, m."""
    horizontal_deg: float = 4.0
    """Regions tilted less than this are horizontal (ground or box tops), deg."""
    vertical_deg: float = 12.0
    """Regions within this of vertical are walls, deg."""
    max_slope_deg: float = 45.0
    """Steeper non-vertical regions are not used as ramps, deg."""
    min_box_height: float = 0.04
    """Tops lower than this above the ground are part of the ground, m."""
    ground_tol: float = 0.05
    """The fit has a ground plane z = 0 if the ground is found within this of z = 0, m."""
    max_slab_thickness: float = 0.3
    """Two parallel sloped regions closer than this (m) are the top and underside of one slab."""
    wall_search: float = 0.12
    """How far (m) from a top's edge estimate a parallel wall may lie to define that side."""
    edge_bin: float = 0.01
    """Histogram bin of the half-density edge estimate, m."""
    seed: int = 0
    """Random seed of RANSAC."""


@dataclass
class _Region:
    normal: np.ndarray  # (3,) unit
    offset: float  # normal . x = offset
    idx: np.ndarray  # indices into the cleaned points

    def tilt_deg(self) -> float:
        return math.degrees(math.acos(min(1.0, abs(float(self.normal[2])))))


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


def _plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def _refine(points: np.ndarray) -> tuple[np.ndarray, float]:
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    n = vt[2]
    if n[2] < 0 or (abs(n[2]) < 1e-9 and n[0] < 0):
        n = -n
    return n, float(n @ c)


def _snapped(points: np.ndarray, cfg: FitCfg) -> tuple[np.ndarray, float]:
    """Least-squares plane of ``points``, snapped to horizontal or vertical when it is within
    ``horizontal_deg`` / ``vertical_deg`` of that: terrain tops and walls are gravity-aligned, and a
    free fit is biased by the blurred points at their edges."""
    n, d = _refine(points)
    tilt = math.degrees(math.acos(min(1.0, abs(float(n[2])))))
    if tilt <= cfg.horizontal_deg:
        n = np.array([0.0, 0.0, 1.0])
    elif tilt >= 90.0 - cfg.vertical_deg:
        n = np.array([n[0], n[1], 0.0]) / math.hypot(n[0], n[1])
    else:
        return n, d
    return n, float(np.median(points @ n))


def _aligned(points: np.ndarray, normal: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """The horizontal and the vertical plane closest to a fitted one (normal, offset = median)."""
    out = []
    if abs(normal[2]) > 0.5:
        out.append((np.array([0.0, 0.0, 1.0]), float(np.median(points[:, 2]))))
    elif math.hypot(normal[0], normal[1]) > 0.5:
        v = np.array([normal[0], normal[1], 0.0]) / math.hypot(normal[0], normal[1])
        out.append((v, float(np.median(points @ v))))
    return [c for c in out if not np.allclose(c[0], normal)]


def _split_regions(points: np.ndarray, normal: np.ndarray, cell: float) -> list[np.ndarray]:
    """Connected regions (index arrays) of points on one plane, by 8-connected raster cells."""
    u, v = _plane_axes(normal)
    uv = np.c_[points @ u, points @ v]
    ij = np.floor((uv - uv.min(axis=0)) / cell).astype(np.int64)
    grid = np.zeros(ij.max(axis=0) + 1, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    grid = ndimage.binary_closing(grid, structure=np.ones((3, 3)), iterations=1) | grid
    labels, count = ndimage.label(grid, structure=np.ones((3, 3)))
    lab = labels[ij[:, 0], ij[:, 1]]
    return [np.flatnonzero(lab == k) for k in range(1, count + 1)]


def _three_point_normals(
    points: np.ndarray,
    normals: np.ndarray,
    seeds: np.ndarray,
    pool: np.ndarray,
    rng: np.random.Generator,
    cos_tol: float,
    radius: float = 0.6,
) -> np.ndarray:
    """Normals (H, 3) of planes through each seed and two random compatible points 0.2-0.6 m from
    it.

    A longer baseline than a PCA neighbourhood gives a far more accurate normal on noisy sloped
    faces; seeds without two such points keep their own normal.
    """
    tree = cKDTree(points[pool])
    out = normals[seeds].copy()
    for i, (s, near) in enumerate(
        zip(seeds, tree.query_ball_point(points[seeds], radius), strict=True)
    ):
        cand = pool[near]
        gap = np.linalg.norm(points[cand] - points[s], axis=1)
        cand = cand[(gap > radius / 3) & (np.abs(normals[cand] @ normals[s]) >= cos_tol)]
        if len(cand) < 2:
            continue
        a, b = points[rng.choice(cand, 2, replace=False)] - points[s]
        n = np.cross(a, b)
        norm = np.linalg.norm(n)
        if norm > 0.2 * np.linalg.norm(a) * np.linalg.norm(b):  # not nearly collinear
            out[i] = n / norm
    return out


def _plane_inliers(
    pts: np.ndarray, nrm: np.ndarray, n: np.ndarray, d: float, tol: float, cos_tol: float
) -> np.ndarray:
    return (np.abs(pts @ n - d) < tol) & (np.abs(nrm @ n) >= cos_tol)


def _refined_plane(
    pts: np.ndarray,
    nrm: np.ndarray,
    n: np.ndarray,
    d: float,
    tol: float,
    cos_tol: float,
    cfg: FitCfg,
) -> tuple[np.ndarray, float, np.ndarray, float]:
    """Iterated least squares of a plane over its inliers: ``(n, d, inliers, quality)``."""
    inl = _plane_inliers(pts, nrm, n, d, tol, cos_tol)
    for _ in range(6):
        if inl.sum() < 3:
            break
        n, d = _snapped(pts[inl], cfg)
        new = _plane_inliers(pts, nrm, n, d, tol, cos_tol)
        if new.sum() < 3:
            break
        # a slightly tilted plane can out-score the true horizontal/vertical one by taking in the
        # blurred points along an edge; prefer the gravity-aligned plane when it keeps most of them
        for cand_n, cand_d in _aligned(pts[new], n):
            cand = _plane_inliers(pts, nrm, cand_n, cand_d, tol, cos_tol)
            if cand.sum() >= 0.85 * new.sum():
                n, d, new = cand_n, cand_d, cand
                break
        if (new == inl).all():
            break
        inl = new
    # MSAC quality (truncated quadratic): a plane cutting diagonally through a thin slab takes in
    # many points but fits none of them well; a true face fits its points to the noise level
    quality = float(np.maximum(0.0, 1.0 - np.square((pts[inl] @ n - d) / tol)).sum())
    return n, d, inl, quality


def extract_planes(points: np.ndarray, normals: np.ndarray, cfg: FitCfg) -> list[_Region]:
    """Planar regions by sequential one-point RANSAC (step 3 of the module docstring)."""
    rng = np.random.default_rng(cfg.seed)
    tol = cfg.plane_tol if cfg.plane_tol is not None else 2.5 * cfg.noise
    cos_tol = math.cos(math.radians(cfg.normal_tol_deg))
    remaining = np.arange(len(points))
    regions: list[_Region] = []
    misses = 0
    for _ in range(cfg.max_planes):
        if len(remaining) < cfg.min_plane_points:
            break
        sub = (
            remaining
            if len(remaining) <= cfg.ransac_subset
            else rng.choice(remaining, cfg.ransac_subset, replace=False)
        )
        seeds = rng.choice(sub, min(cfg.ransac_iterations, len(sub)), replace=False)
        # hypotheses: each seed's own normal, a 3-point normal, and its gravity-aligned versions
        # (horizontal plane through it; vertical plane with its normal's azimuth), which noisy PCA
        # normals rarely hit by themselves
        raw = normals[seeds]
        flat = np.tile([0.0, 0.0, 1.0], (len(seeds), 1))
        wall = np.c_[raw[:, :2], np.zeros(len(seeds))]
        wall /= np.maximum(np.linalg.norm(wall, axis=1, keepdims=True), 1e-12)
        free_n = np.concatenate(
            [raw, _three_point_normals(points, normals, seeds, sub, rng, cos_tol)]
        )
        n0 = np.concatenate([free_n, flat, wall])  # (4H, 3): 2H free, then H flat and H vertical
        d0 = (n0 * np.tile(points[seeds], (4, 1))).sum(axis=1)
        dist = np.abs(points[sub] @ n0.T - d0)  # (S, H)
        compat = np.abs(normals[sub] @ n0.T) >= cos_tol
        score = ((dist < tol) & compat).sum(axis=0)
        pts_r, nrm_r = points[remaining], normals[remaining]

        # locally optimised RANSAC (Chum et al. 2003): refine the best few hypotheses, keep the
        # best after refinement. A noisy seed normal only catches a band of a large sloped face;
        # refinement widens it to the whole face, while a plane cutting diagonally through a thin
        # slab (its top at one end, its underside at the other) fits its points worse.
        h = 2 * len(seeds)
        picks = list(np.argsort(-score[:h])[: cfg.local_refinements])
        picks += list(h + np.argsort(-score[h:])[: cfg.local_refinements])
        results = [
            _refined_plane(pts_r, nrm_r, n0[i], float(d0[i]), tol, cos_tol, cfg) for i in picks
        ]
        quality = np.array([r[3] for r in results])
        free, aligned = quality[: len(picks) // 2], quality[len(picks) // 2 :]
        if aligned.max() >= cfg.aligned_preference * free.max():
            best = len(picks) // 2 + int(np.argmax(aligned))  # see FitCfg.aligned_preference
        else:
            best = int(np.argmax(free))
        n, d, inl, _ = results[best]
        if inl.sum() < cfg.min_plane_points:
            break
        members = remaining[inl]
        before = len(regions)
        for part in _split_regions(points[members], n, cfg.cluster_cell):
            if len(part) < cfg.min_plane_points:
                continue
            idx = members[part]
            pn, pd = _snapped(points[idx], cfg)
            if min(_extent_in_plane(points[idx], pn)) < cfg.min_region_width:
                continue  # a sliver along an edge (blurred points of two faces), not a face
            regions.append(_Region(pn, pd, idx))
        remaining = remaining[~inl]
        misses = misses + 1 if len(regions) == before else 0
        if misses >= 3:
            break  # what is left is scattered points, not faces
    return regions


def reassign(
    points: np.ndarray, normals: np.ndarray, regions: list[_Region], cfg: FitCfg
) -> list[_Region]:
    """Give each region point to the nearby compatible region whose plane is closest, then re-split.

    Sequential extraction hands a big plane the points of a smaller one where the two meet at a
    shallow angle (a ramp's upper end joining a platform); near a region means within ``2 *
    cluster_cell`` of one of its points.
    """
    if len(regions) < 2:
        return regions
    cos_tol = math.cos(math.radians(cfg.normal_tol_deg))
    owner = np.full(len(points), -1)
    for k, r in enumerate(regions):
        owner[r.idx] = k
    members = np.flatnonzero(owner >= 0)
    q, qn = points[members], normals[members]
    cost = np.full((len(members), len(regions)), np.inf)
    for k, r in enumerate(regions):
        near = (
            cKDTree(points[r.idx]).query(q, k=1, distance_upper_bound=2 * cfg.cluster_cell)[0]
            < np.inf
        )
        ok = near & (np.abs(qn @ r.normal) >= cos_tol)
        ok |= owner[members] == k
        cost[ok, k] = np.abs(q[ok] @ r.normal - r.offset)
    new_owner = cost.argmin(axis=1)
    out = []
    for k, r in enumerate(regions):
        idx = members[new_owner == k]
        if len(idx) < cfg.min_plane_points:
            continue
        for part in _split_regions(points[idx], r.normal, cfg.cluster_cell):
            if len(part) < cfg.min_plane_points:
                continue
            sub = idx[part]
            n, d = _snapped(points[sub], cfg)
            if min(_extent_in_plane(points[sub], n)) >= cfg.min_region_width:
                out.append(_Region(n, d, sub))
    return out


def _offset_peaks(offsets: np.ndarray, tol: float, bin_size: float) -> list[tuple[float, float]]:
    """Peaks ``(offset, MSAC quality)`` of the offsets of points along one normal (at most two,
    apart by more than ``2 tol``; the second kept if it has a fifth of the first's quality)."""
    lo, hi = offsets.min() - tol, offsets.max() + tol
    hist, edges = np.histogram(
        offsets, bins=max(3, int(np.ceil((hi - lo) / bin_size))), range=(lo, hi)
    )
    half = int(np.ceil(tol / bin_size))
    x = np.arange(-half, half + 1) * bin_size
    quality = np.convolve(hist, np.maximum(0.0, 1.0 - np.square(x / tol)), mode="same")
    centres = 0.5 * (edges[1:] + edges[:-1])
    first = int(np.argmax(quality))
    peaks = [(float(centres[first]), float(quality[first]))]
    far = np.abs(centres - centres[first]) > 2 * tol
    if far.any():
        second = int(np.flatnonzero(far)[np.argmax(quality[far])])
        if quality[second] >= 0.2 * quality[first]:
            peaks.append((float(centres[second]), float(quality[second])))
    return peaks


def refit_sloped(sloped: list[_Region], points: np.ndarray, cfg: FitCfg) -> list[_Region]:
    """Re-fit the sloped regions' points jointly: for each slope orientation, the normal whose
    offset histogram has the sharpest one or two peaks (a face, or a slab's top and underside
    sharing it), refined by least squares with the clusters' means removed.

    Greedy plane extraction on a thin slab with noisy normals tends to return planes that cut
    diagonally through it (its top at one end, its underside at the other); the offset histogram
    along such a plane's normal is smeared, so the search below does not pick it.
    """
    if not sloped:
        return []
    tol = cfg.plane_tol if cfg.plane_tol is not None else 2.5 * cfg.noise
    pool = np.unique(np.concatenate([r.idx for r in sloped]))
    seeds = [
        r.normal if r.normal[2] > 0 else -r.normal
        for r in sorted(sloped, key=lambda r: -len(r.idx))
    ]
    out: list[_Region] = []
    for _ in range(4):
        if len(pool) < cfg.min_plane_points or not seeds:
            break
        pts = points[pool]
        cands = []
        for n in seeds:
            u, v = _plane_axes(n)
            for a in np.radians(np.arange(-8, 9, 2)):
                for b in np.radians(np.arange(-8, 9, 2)):
                    c = n + math.tan(a) * u + math.tan(b) * v
                    cands.append(c / np.linalg.norm(c))
        scored = [(sum(q for _, q in _offset_peaks(pts @ c, tol, cfg.noise / 2)), c) for c in cands]
        n = max(scored, key=lambda t: t[0])[1]
        for _ in range(4):
            peaks = _offset_peaks(pts @ n, tol, cfg.noise / 2)
            groups = [np.abs(pts @ n - off) < tol for off, _ in peaks]
            stacked = np.concatenate([pts[g] - pts[g].mean(axis=0) for g in groups if g.sum() >= 3])
            n = np.linalg.svd(stacked, full_matrices=False)[2][2]
            n = n if n[2] > 0 else -n
        peaks = _offset_peaks(pts @ n, tol, cfg.noise / 2)
        taken = np.zeros(len(pool), bool)
        for off, _ in peaks:
            member = np.abs(pts @ n - off) < tol
            taken |= member
            idx = pool[member]
            if len(idx) < cfg.min_plane_points:
                continue
            for part in _split_regions(points[idx], n, cfg.cluster_cell):
                if len(part) >= cfg.min_plane_points:
                    out.append(
                        _Region(n.copy(), float(np.median(points[idx[part]] @ n)), idx[part])
                    )
        pool = pool[~taken]
        seeds = [s for s in seeds if s @ n < math.cos(math.radians(10.0))]
    return out


def _merge_coplanar(regions: list[_Region], points: np.ndarray, cfg: FitCfg) -> list[_Region]:
    """Merge horizontal regions at the same height (within the plane tolerance) that touch (closer
    than two raster cells): one top split by a seam of points taken by another plane."""
    tol = cfg.plane_tol if cfg.plane_tol is not None else 2.5 * cfg.noise
    regions = sorted(regions, key=lambda r: -len(r.idx))
    merged: list[_Region] = []
    for r in regions:
        z = float(np.median(points[r.idx, 2]))
        for m in merged:
            if abs(float(np.median(points[m.idx, 2])) - z) > tol:
                continue
            gap = cKDTree(points[m.idx, :2]).query(points[r.idx, :2], k=1)[0].min()
            if gap < 2 * cfg.cluster_cell:
                m.idx = np.concatenate([m.idx, r.idx])
                break
        else:
            merged.append(_Region(r.normal, r.offset, r.idx.copy()))
    for m in merged:
        m.offset = float(np.median(points[m.idx, 2]))
    return merged


def _extent_in_plane(points: np.ndarray, normal: np.ndarray) -> tuple[float, float]:
    """Robust widths (m) of planar points along the two principal in-plane directions (5-95%)."""
    u, v = _plane_axes(normal)
    uv = np.c_[points @ u, points @ v]
    uv = uv - uv.mean(axis=0)
    _, _, vt = np.linalg.svd(uv, full_matrices=False)
    proj = uv @ vt.T
    lo, hi = np.quantile(proj, [0.05, 0.95], axis=0)
    return float((hi - lo)[0] / 0.9), float((hi - lo)[1] / 0.9)


def _polygon(points: np.ndarray, normal: np.ndarray, offset: float) -> PlanarPolygon | None:
    u, v = _plane_axes(normal)
    uv = np.c_[points @ u, points @ v]
    try:
        hull = ConvexHull(uv)
    except Exception:  # noqa: BLE001 - degenerate region
        return None
    ring = uv[hull.vertices]
    verts = normal * offset + ring[:, :1] * u + ring[:, 1:] * v
    return PlanarPolygon(normal=normal, offset=offset, vertices=verts)


def half_density_edges(coords: np.ndarray, bin_size: float = 0.01) -> tuple[float, float]:
    """Edges (lo, hi) of a blurred uniform 1-D distribution: where the density halves."""
    c = np.asarray(coords, float)
    if len(c) < 20:
        return float(c.min()), float(c.max())
    lo, hi = np.quantile(c, [0.001, 0.999])
    lo, hi = lo - 3 * bin_size, hi + 3 * bin_size
    edges = np.arange(lo, hi + bin_size, bin_size)
    hist, edges = np.histogram(c, bins=edges)
    hist = np.convolve(hist, np.ones(3) / 3, mode="same")
    centres = 0.5 * (edges[1:] + edges[:-1])
    q1, q3 = np.quantile(c, [0.25, 0.75])
    mid = (centres >= q1) & (centres <= q3)
    half = 0.5 * (float(np.median(hist[mid])) if mid.any() else hist.max())
    above = np.flatnonzero(hist >= half)
    i, j = int(above[0]), int(above[-1])

    def cross(
        a: int, b: int
    ) -> float:  # linear interpolation of the half crossing between bins a, b
        ha, hb = hist[a], hist[b]
        t = 0.0 if hb == ha else (half - ha) / (hb - ha)
        return float(centres[a] + t * (centres[b] - centres[a]))

    left = cross(i - 1, i) if i > 0 else float(centres[0])
    right = cross(j + 1, j) if j + 1 < len(hist) else float(centres[-1])
    return left, right


def _axis_yaw(normals_xy: np.ndarray, weights: np.ndarray) -> float:
    ang = np.arctan2(normals_xy[:, 1], normals_xy[:, 0])
    z = (weights * np.exp(4j * ang)).sum()
    return float(np.angle(z) / 4.0)


def _box_from_top(
    top: _Region, walls: list[_Region], points: np.ndarray, bottom: float, cfg: FitCfg
) -> tuple[Box, list[int]]:
    """A box from a horizontal top region and the walls around it (step 5), and the walls used."""
    tp = points[top.idx]
    height = float(np.median(tp[:, 2]))
    xy = tp[:, :2]
    tree = cKDTree(xy)
    own, own_w = [], []
    for k, w in enumerate(walls):
        wp = points[w.idx]
        below = wp[:, 2] <= height + cfg.noise * 2.5
        near = tree.query(wp[:, :2], k=1, distance_upper_bound=cfg.wall_search)[0] < np.inf
        # its own wall ends at the top (a taller neighbour's wall rises above it)
        if below.mean() >= 0.8 and (below & near).sum() >= max(20, 0.3 * len(wp)):
            own.append(k)
            own_w.append(float((below & near).sum()))
    if own:
        yaw = _axis_yaw(np.array([walls[k].normal[:2] for k in own]), np.array(own_w))
    else:
        transform, _ = trimesh.bounds.oriented_bounds_2D(xy)
        yaw = math.atan2(transform[0, 1], transform[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    axes = np.array([[c, s], [-s, c]])  # rows: box x and y axes in the world xy
    centre = xy.mean(axis=0)
    local = (xy - centre) @ axes.T
    sides = []
    used = []
    for a in range(2):
        lo, hi = half_density_edges(local[:, a], cfg.edge_bin)
        estimates = (lo, hi)
        t_lo, t_hi = np.quantile(local[:, 1 - a], [0.05, 0.95])
        for est in (lo, hi):
            # the largest qualifying wall wins: a sliver parallel to a wall along its blurred edge
            # may lie closer to the (inward-biased) estimate than the wall itself
            best, best_count = est, 0
            for k, w in enumerate(walls):
                wn = w.normal[:2] / max(np.linalg.norm(w.normal[:2]), 1e-12)
                if abs(wn @ axes[a]) < math.cos(math.radians(10.0)):
                    continue
                wp = points[w.idx]
                wl = (wp[:, :2] - centre) @ axes.T
                # where the wall's plane crosses the line through the centre along this axis
                pos = float((w.offset - w.normal[:2] @ centre) / (w.normal[:2] @ axes[a]))
                if abs(pos - est) >= cfg.wall_search or len(w.idx) <= best_count:
                    continue
                span = np.quantile(wl[:, 1 - a], [0.05, 0.95])
                overlap = min(span[1], t_hi) - max(span[0], t_lo)
                reaches = (
                    wp[:, 2].max() >= height - 0.1 and wp[:, 2].min() <= height + cfg.wall_search
                )
                if overlap >= 0.3 * (t_hi - t_lo) and reaches:
                    best, best_count = pos, len(w.idx)
                    used.append(k)
            sides.append(best)
        if sides[-1] - sides[-2] < 0.5 * (estimates[1] - estimates[0]):
            sides[-2:] = (
                estimates  # one wall taken for both sides of a narrow top: keep the estimates
            )
    x_lo, x_hi, y_lo, y_hi = sides
    mid = centre + np.array([(x_lo + x_hi) / 2, (y_lo + y_hi) / 2]) @ axes
    half = ((x_hi - x_lo) / 2, (y_hi - y_lo) / 2, (height - bottom) / 2)
    box = Box(center=(mid[0], mid[1], (height + bottom) / 2), half_extents=half, yaw=yaw)
    return _canonical(box), used


def _wall_crossing(
    centre: np.ndarray,
    direction: np.ndarray,
    est: float,
    walls: list[_Region],
    points: np.ndarray,
    cfg: FitCfg,
) -> float:
    """Where the line ``centre + t * direction`` meets a parallel wall near ``t = est``."""
    d_xy = direction[:2] / max(np.linalg.norm(direction[:2]), 1e-12)
    best, best_count = est, 0  # the largest qualifying wall wins (see _box_from_top)
    edge_point = centre + est * direction
    for w in walls:
        w_xy = w.normal[:2] / max(np.linalg.norm(w.normal[:2]), 1e-12)
        if abs(w_xy @ d_xy) < math.cos(math.radians(10.0)):
            continue
        pos = float((w.offset - w.normal @ centre) / (w.normal @ direction))
        if abs(pos - est) >= cfg.wall_search or len(w.idx) <= best_count:
            continue
        if np.min(np.linalg.norm(points[w.idx] - edge_point, axis=1)) < 2 * cfg.wall_search:
            best, best_count = pos, len(w.idx)
    return best


def _slope_rectangle(
    region: _Region, points: np.ndarray, walls: list[_Region], bottom: float, cfg: FitCfg
) -> np.ndarray:
    """Corners (4, 3) of a sloped region's rectangle: half-density edges across and along the slope,
    moved onto a parallel wall next to them, and the downhill edge onto the ground where it meets
    it."""
    flip = 1.0 if region.normal[2] > 0 else -1.0
    n, offset = flip * region.normal, flip * region.offset
    across = np.array([-n[1], n[0], 0.0])
    across /= np.linalg.norm(across)
    up = np.cross(n, across)
    if up[2] < 0:
        up, across = -up, -across
    rp = points[region.idx]
    centre = rp.mean(axis=0)
    centre = centre - n * (n @ centre - offset)  # onto the plane
    loc = np.c_[(rp - centre) @ across, (rp - centre) @ up]
    a_lo, a_hi = half_density_edges(loc[:, 0], cfg.edge_bin)
    u_lo, u_hi = half_density_edges(loc[:, 1], cfg.edge_bin)
    a_lo, a_hi = (_wall_crossing(centre, across, a, walls, points, cfg) for a in (a_lo, a_hi))
    u_hi = _wall_crossing(centre, up, u_hi, walls, points, cfg)
    if flip > 0 and centre[2] + u_lo * up[2] < bottom + cfg.wall_search * up[2] + 2.5 * cfg.noise:
        u_lo = (bottom - centre[2]) / up[2]  # a top face that runs into the ground
    return np.array([centre + a * across + u * up for a in (a_lo, a_hi) for u in (u_lo, u_hi)])


def _ramp_solids(
    sloped: list[_Region], walls: list[_Region], points: np.ndarray, bottom: float, cfg: FitCfg
) -> list[trimesh.Trimesh]:
    """Ramp solids from sloped regions: two parallel regions close together are the top and
    underside of a slab (their rectangles' convex hull); a lone region is a wedge down to the
    ground."""
    oriented = [
        (r.normal if r.normal[2] > 0 else -r.normal, r.offset if r.normal[2] > 0 else -r.offset)
        for r in sloped
    ]
    used: set[int] = set()
    solids = []
    order = np.argsort([-len(r.idx) for r in sloped])
    for i in order:
        if i in used:
            continue
        used.add(int(i))
        top = _slope_rectangle(sloped[i], points, walls, bottom, cfg)
        mate = None
        for j in order:
            if j in used:
                continue
            parallel = oriented[i][0] @ oriented[j][0] >= math.cos(math.radians(5.0))
            gap = oriented[i][1] - oriented[j][1]
            if parallel and abs(gap) <= cfg.max_slab_thickness:
                other = _slope_rectangle(sloped[j], points, walls, bottom, cfg)
                lo_i, hi_i = top[:, :2].min(axis=0), top[:, :2].max(axis=0)
                lo_j, hi_j = other[:, :2].min(axis=0), other[:, :2].max(axis=0)
                if (np.minimum(hi_i, hi_j) > np.maximum(lo_i, lo_j)).all():
                    mate = other
                    used.add(int(j))
                    break
        if mate is not None:
            corners = np.concatenate([top, mate])
        else:
            base = top.copy()
            base[:, 2] = np.minimum(bottom, top[:, 2])
            corners = np.concatenate([top, base])
        solids.append(trimesh.convex.convex_hull(corners))
    return solids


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
