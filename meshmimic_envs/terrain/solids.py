"""Closed solids from fitted planar regions: boxes from horizontal tops and their walls, ramps and
slabs from sloped faces (step 5 of the :mod:`meshmimic_envs.terrain.fit` docstring)."""

from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from meshmimic_envs.terrain.fit_cfg import FitCfg
from meshmimic_envs.terrain.planes import _Region
from meshmimic_envs.terrain.primitives import Box, _canonical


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
