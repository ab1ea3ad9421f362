"""The terrain of a monocular capture: the fit of its metric background cloud and the TSDF of the
penetration and foot terms (:func:`build_scene`, :func:`terrain_tsdf`), and the completion of the
fitted primitives with the ground prior (:func:`complete_terrain`).

:func:`meshmimic_envs.terrain.fit_terrain` sees one camera's partial, noisy view. Per-frame camera
jitter of a few tenths of a degree tilts each frame's cloud by centimetres at the range of the
floor, so the floor arrives as a band of several centimetres, which the fit may split into a ground
plane and thin "boxes" lying on it; a top seen at a grazing angle is sparse towards its far edge,
so a box comes out shallower than it is. The capture's world frame has its ground at ``z = 0``
(docs/capture.md), which fixes both:

1. **ground**: the ground plane is ``z = 0``; boxes whose top lies less than ``min_top`` above it
   are pieces of the floor and are dropped;
2. **extrusion**: every box stands on the ground (its bottom moved to ``z = 0``);
3. **duplicates**: two boxes whose footprints overlap by more than half of the smaller one's and
   whose tops differ by less than ``merge_dz`` are one box split into two layers by the noise; the
   taller is kept;
4. **extent**: each side of a box that faces away from the camera moves outwards to the
   ``extent_quantile`` quantile of its top points (within ``top_tol`` of its top height, normal
   within 30 deg of vertical, inside its footprint grown by ``search``) along that axis, when the
   fit's edge lies inside it, and then by the length that the pixel rows lost at its depth edge
   span on the top. The fit's half-density edge assumes a uniform point density over the top; a
   grazing view thins it towards the far edge, and at ten degrees one pixel row covers ten
   centimetres of the top, so the rows dropped with the depth edge (the far edge's flying pixels)
   cut the box short. Sides never move inwards; sides facing the camera keep the fit's (wall)
   edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from meshmimic_envs.errors import InvalidCapture, InvalidTerrain
from meshmimic_envs.reconstruct.config import ReconstructCfg
from meshmimic_envs.terrain import TSDF, Box, Terrain, fit_terrain


@dataclass(kw_only=True)
class SceneCfg:
    """Settings of :func:`complete_terrain`."""

    min_top: float = 0.08
    """Boxes whose top is lower than this above the ground are floor, m."""
    merge_dz: float = 0.12
    """Overlapping boxes whose tops differ by less than this are one box, m."""
    top_tol: float = 0.06
    """Points within this of a box's top height (and with a near-vertical normal) are its top, m."""
    search: float = 0.3
    """A box's top points are sought inside its footprint grown by this, m."""
    extent_quantile: float = 0.02
    """Quantile of the top points' coordinates that each side reaches (and the opposite one at
    ``1 - extent_quantile``)."""
    max_far_growth: float = 0.25
    """Most a far side moves for the pixel rows lost at its depth edge, m."""
    min_top_points: int = 30
    """Fewer top points than this leave a box's sides as fitted."""


def _footprint_overlap(a: Box, b: Box, samples: int = 24) -> float:
    """Fraction of ``a``'s footprint inside ``b``'s (on a ``samples x samples`` grid)."""
    g = (np.arange(samples) + 0.5) / samples * 2 - 1
    u, v = np.meshgrid(g * a.half_extents[0], g * a.half_extents[1])
    ca, sa = math.cos(a.yaw), math.sin(a.yaw)
    x = a.center[0] + ca * u - sa * v
    y = a.center[1] + sa * u + ca * v
    cb, sb = math.cos(b.yaw), math.sin(b.yaw)
    dx, dy = x - b.center[0], y - b.center[1]
    lu, lv = cb * dx + sb * dy, -sb * dx + cb * dy
    inside = (np.abs(lu) <= b.half_extents[0]) & (np.abs(lv) <= b.half_extents[1])
    return float(inside.mean())


def _top(box: Box) -> float:
    return float(box.center[2] + box.half_extents[2])


def _area(box: Box) -> float:
    return 4.0 * box.half_extents[0] * box.half_extents[1]


def _widened(
    box: Box,
    points: np.ndarray,
    normals: np.ndarray,
    cfg: SceneCfg,
    viewpoint: np.ndarray | None,
    pixel_angle: float,
    lost_px: float,
) -> Box:
    """``box`` with each side facing away from ``viewpoint`` (every side without one) moved out to
    the quantile of its top points (step 4)."""
    top = _top(box)
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    d = points[:, :2] - np.asarray(box.center[:2])
    local = np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]]
    half = np.asarray(box.half_extents[:2], float)
    on_top = (
        (np.abs(points[:, 2] - top) < cfg.top_tol)
        & (np.abs(normals[:, 2]) > math.cos(math.radians(30.0)))
        & np.all(np.abs(local) <= half + cfg.search, axis=1)
    )
    if on_top.sum() < cfg.min_top_points:
        return box
    q = cfg.extent_quantile
    lo = np.minimum(-half, np.quantile(local[on_top], q, axis=0))
    hi = np.maximum(half, np.quantile(local[on_top], 1 - q, axis=0))
    if viewpoint is not None:  # a side facing the camera is seen (its wall fixed it): keep it
        dv = np.asarray(viewpoint[:2], float) - np.asarray(box.center[:2])
        toward = np.array([c * dv[0] + s * dv[1], -s * dv[0] + c * dv[1]])  # box frame
        lo = np.where(toward < -half, -half, lo)
        hi = np.where(toward > half, half, hi)
        if lost_px > 0 and viewpoint[2] > top:
            # the far edge's last pixel rows fall on the depth edge and are dropped; at a grazing
            # angle one row spans (distance / focal) / sin(elevation) of the top
            dist = math.hypot(float(np.linalg.norm(dv)), float(viewpoint[2] - top))
            row = lost_px * pixel_angle * dist * dist / float(viewpoint[2] - top)
            ray = -toward / max(float(np.linalg.norm(toward)), 1e-9)  # away from the camera
            grow = np.minimum(row * np.abs(ray), cfg.max_far_growth)
            lo = np.where(toward > half, lo - grow, lo)
            hi = np.where(toward < -half, hi + grow, hi)
    mid = (lo + hi) / 2
    centre = np.asarray(box.center[:2]) + np.array(
        [c * mid[0] - s * mid[1], s * mid[0] + c * mid[1]]
    )
    return replace(
        box,
        center=(float(centre[0]), float(centre[1]), box.center[2]),
        half_extents=(float((hi - lo)[0] / 2), float((hi - lo)[1] / 2), box.half_extents[2]),
    )


def complete_terrain(
    terrain: Terrain,
    points: np.ndarray,
    normals: np.ndarray,
    cfg: SceneCfg | None = None,
    *,
    viewpoint: np.ndarray | None = None,
    pixel_angle: float = 0.0,
    lost_px: float = 0.0,
) -> Terrain:
    """The fitted ``terrain`` with the ground at ``z = 0`` and its boxes completed (see the module
    docstring); ``points (N, 3)`` and ``normals (N, 3)`` are the cloud it was fitted to, m.

    With ``viewpoint`` (3,) (the mean camera position, m) only the sides that the camera sees from
    behind move (a side the camera faces was seen with its wall); without it, every side may.
    ``pixel_angle`` (rad, 1 / focal length in pixels) and ``lost_px`` (pixel rows the cloud lost
    at a depth edge) move each far side out by the length those rows span on the top."""
    cfg = cfg or SceneCfg()
    boxes = [b for b in terrain.boxes if _top(b) >= cfg.min_top]
    boxes.sort(key=lambda b: -_top(b))
    kept: list[Box] = []
    for b in boxes:
        duplicate = any(
            _top(k) - _top(b) < cfg.merge_dz
            and _footprint_overlap(*sorted((b, k), key=_area)) > 0.5
            for k in kept
        )
        if not duplicate:
            kept.append(b)
    out = []
    for b in kept:
        b = _widened(b, points, normals, cfg, viewpoint, pixel_angle, lost_px)
        top = _top(b)
        out.append(
            replace(
                b,
                center=(b.center[0], b.center[1], top / 2),
                half_extents=(b.half_extents[0], b.half_extents[1], top / 2),
            )
        )
    meshes = tuple(
        m for m in terrain.meshes if float(np.asarray(m.vertices)[:, 2].max()) >= cfg.min_top
    )
    return replace(
        terrain,
        boxes=tuple(out),
        ground=True,
        meshes=meshes,
        metadata={
            **terrain.metadata,
            "completed": {
                "boxes_fitted": len(terrain.boxes),
                "boxes_kept": len(out),
                "meshes_dropped": len(terrain.meshes) - len(meshes),
            },
        },
    )


def scene_bounds(joints_w: np.ndarray, cfg: ReconstructCfg) -> np.ndarray:
    """``(2, 3)`` region of the scene to reconstruct: the person's bounds grown by the margins,
    metres."""
    lo, hi = joints_w.reshape(-1, 3).min(0), joints_w.reshape(-1, 3).max(0)
    lo[:2] -= cfg.scene_margin
    hi[:2] += cfg.scene_margin
    lo[2], hi[2] = min(lo[2], 0.0) - 0.3, hi[2] + cfg.scene_top
    return np.stack([lo, hi])


def build_scene(
    points_w: np.ndarray,
    normals_w: np.ndarray,
    bounds: np.ndarray,
    cfg: ReconstructCfg,
    name: str,
    *,
    sdf_bounds: np.ndarray | None = None,
    viewpoint: np.ndarray | None = None,
    pixel_angle: float = 0.0,
):
    """Terrain primitives and TSDF of the metric background cloud inside ``bounds`` (2, 3).

    The fit sees at most ``cfg.fit_points`` of the points (an even random subsample: the fit's
    edge estimates read point densities, which such a subsample keeps). The TSDF covers
    ``sdf_bounds`` (default ``bounds``): only the region the body visits is ever queried.
    """
    inside = np.all((points_w >= bounds[0]) & (points_w <= bounds[1]), axis=1)
    points_w, normals_w = points_w[inside], normals_w[inside]
    if len(points_w) < 10:
        raise InvalidCapture(
            f"{name}: the background cloud has only {len(points_w)} points near the person"
        )
    fit_p, fit_n = points_w, normals_w
    if cfg.fit_points and len(points_w) > cfg.fit_points:
        pick = np.sort(
            np.random.default_rng(0).choice(len(points_w), cfg.fit_points, replace=False)
        )
        fit_p, fit_n = points_w[pick], normals_w[pick]
    try:
        terrain = fit_terrain(fit_p, fit_n)
        if cfg.complete_scene:
            terrain = complete_terrain(
                terrain,
                fit_p,
                fit_n,
                viewpoint=viewpoint,
                pixel_angle=pixel_angle,
                lost_px=1.0,  # the pixel next to the depth edge
            )
    except InvalidTerrain as exc:  # keep the motion: fall back to the ground plane and say why
        terrain = Terrain(name="ground (fit failed)", ground=True, metadata={"fit_error": str(exc)})
    grid = bounds if sdf_bounds is None else sdf_bounds
    if cfg.pen_sdf == "terrain":
        return terrain, None
    if cfg.pen_sdf == "tsdf_points":
        return terrain, TSDF.from_points(
            points_w,
            normals_w,
            voxel_size=cfg.tsdf_voxel,
            truncation=cfg.tsdf_truncation,
            bounds=grid,
        )
    return terrain, terrain_tsdf(terrain, grid, cfg.tsdf_voxel, cfg.tsdf_truncation)


def terrain_tsdf(terrain, bounds: np.ndarray, voxel: float, truncation: float):
    """The :class:`~meshmimic_envs.terrain.TSDF` of ``terrain``'s exact SDF on the grid of
    ``bounds`` (2, 3), m (the nodes of ``TSDF.from_mesh``).

    Only nodes within ``truncation`` of a solid's bounding box or of the ground get the exact
    (vectorised) SDF; every other node is farther than the truncation from all surfaces, so it
    holds ``+truncation`` without evaluation.
    """
    bounds = np.asarray(bounds, float)
    shape = tuple(int(n) for n in np.ceil((bounds[1] - bounds[0]) / voxel).astype(int) + 2)
    axes = [bounds[0, d] + voxel * np.arange(shape[d]) for d in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    near = np.zeros(len(nodes), bool)
    if terrain.ground:
        near |= nodes[:, 2] < truncation
    solids = [b.corners() for b in terrain.boxes] + [np.asarray(m.vertices) for m in terrain.meshes]
    for corners in solids:
        lo, hi = corners.min(axis=0) - truncation, corners.max(axis=0) + truncation
        near |= np.all((nodes >= lo) & (nodes <= hi), axis=1)
    values = np.full(len(nodes), truncation)
    if near.any():
        values[near] = np.clip(terrain.sdf(nodes[near])[0], -truncation, truncation)
    return TSDF(bounds[0].copy(), float(voxel), float(truncation), values.reshape(shape))


def body_bounds(points_w: np.ndarray, margin: float) -> np.ndarray:
    """``(2, 3)`` bounds of world points ``(..., 3)`` grown by ``margin`` m on every side."""
    flat = points_w.reshape(-1, 3)
    return np.stack([flat.min(0) - margin, flat.max(0) + margin])
