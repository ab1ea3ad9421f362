"""The terrain stage of :func:`~meshmimic_envs.reconstruct.reconstruct`: the region to
reconstruct, the fit of the metric background cloud and its completion (:mod:`.scene`), and the
TSDF of the penetration and foot terms."""

from __future__ import annotations

import numpy as np

from meshmimic_envs.errors import InvalidCapture, InvalidTerrain
from meshmimic_envs.reconstruct.config import ReconstructCfg
from meshmimic_envs.reconstruct.scene import complete_terrain
from meshmimic_envs.terrain import TSDF, Terrain, fit_terrain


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
    support: np.ndarray | None = None,
):
    """Terrain primitives and TSDF of the metric background cloud inside ``bounds`` (2, 3).

    The fit sees at most ``cfg.fit_points`` of the points (an even random subsample: the fit's
    edge estimates read point densities, which such a subsample keeps). The TSDF covers
    ``sdf_bounds`` (default ``bounds``): only the region the body visits is ever queried. The
    solids that the completion infers from walls and feet (``complete_walls``,
    ``complete_support``) are in the returned terrain but not in the TSDF of the penetration and
    foot terms: their depth is a guess, and the feet they come from would only be pulled onto
    their own estimate (with the pose fixed, pushing a foot out of a guessed box moved the whole
    body and the scale by 2 %).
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
    seen = None  # the completion from what the camera saw (steps 1-4), for the TSDF
    try:
        terrain = fit_terrain(fit_p, fit_n)
        if cfg.complete_scene:
            kw = dict(viewpoint=viewpoint, pixel_angle=pixel_angle, lost_px=1.0)  # lost_px: the
            # pixel next to the depth edge
            seen = complete_terrain(terrain, fit_p, fit_n, **kw)
            if cfg.complete_walls or (cfg.complete_support and support is not None):
                terrain = complete_terrain(
                    terrain,
                    fit_p,
                    fit_n,
                    **kw,
                    walls=cfg.complete_walls,
                    support=support if cfg.complete_support else None,
                )
            else:
                terrain = seen
    except InvalidTerrain as exc:  # keep the motion: fall back to the ground plane and say why
        terrain = Terrain(name="ground (fit failed)", ground=True, metadata={"fit_error": str(exc)})
    seen = terrain if seen is None else seen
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
    return terrain, terrain_tsdf(seen, grid, cfg.tsdf_voxel, cfg.tsdf_truncation)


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
