"""Planar regions of a terrain point cloud: sequential RANSAC plane extraction, reassignment,
joint re-fit of sloped faces, coplanar merging and the regions' polygons (steps 3-4 of the
:mod:`meshmimic_envs.terrain.fit` docstring)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, cKDTree

from meshmimic_envs.terrain.fit_cfg import FitCfg
from meshmimic_envs.terrain.primitives import PlanarPolygon


@dataclass
class _Region:
    normal: np.ndarray  # (3,) unit
    offset: float  # normal . x = offset
    idx: np.ndarray  # indices into the cleaned points

    def tilt_deg(self) -> float:
        return math.degrees(math.acos(min(1.0, abs(float(self.normal[2])))))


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
    out = normals[seeds].copy()
    # every seed's candidates at once (dense: a few hundred seeds x a few thousand pool points,
    # the same per-pair arithmetic as the per-seed loop, and the candidates in pool order as
    # ``query_ball_point`` returns them), then one draw per seed in seed order: the random stream
    # and the result are those of the loop (``_three_point_normals_loop``, kept for the test) at a
    # fraction of its cost (listing ~80k neighbours from the KD-tree a plane dominated the fit)
    diff = points[pool][None, :, :] - points[seeds][:, None, :]  # (H, P, 3)
    gap = np.linalg.norm(diff, axis=2)
    ok = (gap <= radius) & (gap > radius / 3)
    ok &= np.abs(normals[seeds] @ normals[pool].T) >= cos_tol
    for i, row in enumerate(ok):
        cand = pool[row]
        if len(cand) < 2:
            continue
        a, b = points[rng.choice(cand, 2, replace=False)] - points[seeds[i]]
        # np.cross and np.linalg.norm of one vector, written out (the same float operations:
        # products then differences; sqrt of the vector's dot with itself): their call overhead
        # was most of this loop
        n = np.array(
            [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
        )
        norm = math.sqrt(n.dot(n))
        if norm > 0.2 * math.sqrt(a.dot(a)) * math.sqrt(b.dot(b)):  # not nearly collinear
            out[i] = n / norm
    return out


def _three_point_normals_loop(
    points: np.ndarray,
    normals: np.ndarray,
    seeds: np.ndarray,
    pool: np.ndarray,
    rng: np.random.Generator,
    cos_tol: float,
    radius: float = 0.6,
) -> np.ndarray:
    """The per-seed loop that :func:`_three_point_normals` vectorises (reference for its test)."""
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
