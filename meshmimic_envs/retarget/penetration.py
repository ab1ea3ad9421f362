"""Terrain penetration correction (MeshMimic): shift each frame's root out of the terrain along the
SDF gradient.

Per frame, evaluate the robot's collision spheres in the terrain's signed distance field
(``terrain.sdf`` or a :class:`meshmimic_envs.terrain.TSDF`'s ``query``: any ``f(points) -> (dist,
grad)``). The direction is the mean SDF gradient over the spheres that penetrate or lie within
``near`` of the surface, normalised; a line search (bracketing by doubling, then bisection) finds
the smallest offset ``alpha`` along it with::

    min_i sdf(p_i + alpha d) - r_i >= -tolerance

With ``capsules``, each capsule's axis point nearest the terrain
(:meth:`G1Kinematics.capsule_closest_points`) joins the spheres, so that a box edge between two
spheres counts. Offsets ``o_t = alpha_t d_t`` are smoothed over time (Gaussian, ``sigma`` frames)
so the root does not jump; where smoothing shrank a frame's offset below what it needs, the
shortfall along ``d_t`` is added back.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.ndimage import gaussian_filter1d

from meshmimic_envs.retarget.kinematics import G1Kinematics

SdfFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def _min_clearance(sdf: SdfFn, points: np.ndarray, radius: np.ndarray) -> float:
    return float(np.min(np.asarray(sdf(points)[0]) - radius))


def frame_offset(
    sdf: SdfFn,
    points: np.ndarray,
    radius: np.ndarray,
    *,
    tolerance: float,
    near: float,
    max_offset: float = 0.5,
    iters: int = 30,
) -> tuple[float, np.ndarray]:
    """Smallest ``alpha`` (m) and unit direction ``d`` (3,) clearing the points (N, 3) to
    ``-tolerance``."""
    dist, grad = sdf(points)
    clear = np.asarray(dist) - radius
    if clear.min() >= -tolerance:
        return 0.0, np.array([0.0, 0.0, 1.0])
    sel = clear < near
    d = np.asarray(grad)[sel].mean(axis=0)
    n = np.linalg.norm(d)
    d = d / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])

    def ok(alpha: float) -> bool:
        return _min_clearance(sdf, points + alpha * d, radius) >= -tolerance

    hi = max(-clear.min(), 1e-3)
    while not ok(hi):
        hi *= 2.0
        if hi > max_offset:
            return max_offset, d
    lo = 0.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
        if hi - lo < 1e-5:
            break
    return hi, d


def penetration_offsets(
    qpos: np.ndarray,
    sdf: SdfFn,
    *,
    tolerance: float = 0.005,
    near: float = 0.01,
    sigma: float = 2.0,
    kin: G1Kinematics | None = None,
    capsules: bool = False,
) -> np.ndarray:
    """``(T, 3)`` smoothed root offsets that bring every frame of ``qpos`` (T, 36) out of the
    terrain, m."""
    kin = kin or G1Kinematics()
    pts = kin.collision_points_trajectory(qpos)
    alphas = np.zeros(len(qpos))
    dirs = np.zeros((len(qpos), 3))
    for t in range(len(qpos)):
        points, radius = pts[t], kin.point_radius
        if capsules:
            points, radius = _with_capsule_points(kin, qpos[t], sdf, points, tolerance + near)
        alphas[t], dirs[t] = frame_offset(sdf, points, radius, tolerance=tolerance, near=near)
    raw = alphas[:, None] * dirs
    if not np.any(alphas > 0):
        return raw
    smooth = (
        gaussian_filter1d(raw, sigma, axis=0, mode="nearest") if sigma > 0 and len(raw) > 1 else raw
    )
    short = alphas - np.einsum("ti,ti->t", smooth, dirs)
    return smooth + np.maximum(short, 0.0)[:, None] * dirs


def _with_capsule_points(kin: G1Kinematics, q: np.ndarray, sdf: SdfFn, points, within: float):
    """``points`` (the spheres at ``q``) and their radii, plus the nearest axis point of each
    capsule whose spheres come within ``within`` + its sphere gap of the terrain."""
    clear = np.asarray(sdf(points)[0]) - kin.point_radius
    sphere_min = np.array([clear[ix].min() for ix in kin.capsule_points])
    caps = np.flatnonzero(sphere_min < within + kin.capsule_gap)
    kin.set(q)
    extra, _, _ = kin.capsule_closest_points(sdf, caps)
    return (
        np.concatenate([points, extra]),
        np.concatenate([kin.point_radius, kin.capsule_radius[caps]]),
    )


def correct_penetration(
    qpos: np.ndarray,
    sdf: SdfFn,
    *,
    tolerance: float = 0.005,
    near: float = 0.01,
    sigma: float = 2.0,
    kin: G1Kinematics | None = None,
    capsules: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """``qpos`` with the root shifted by :func:`penetration_offsets`; returns (qpos (T, 36), offsets
    (T, 3))."""
    offsets = penetration_offsets(
        qpos, sdf, tolerance=tolerance, near=near, sigma=sigma, kin=kin, capsules=capsules
    )
    out = np.array(qpos, dtype=float, copy=True)
    out[:, :3] += offsets
    return out, offsets
