"""Terrain augmentation: retarget one human motion onto a terrain whose boxes are resized.

As OmniRetarget augments its data, the interaction mesh is deformed with the terrain: the human's
Laplacian coordinates (keypoints + samples of the *original* terrain) stay the targets, while the
robot's mesh uses the same terrain samples moved by the terrain's deformation. For a box resized
from half extents ``(hx, hy, hz)`` (bottom fixed) to ``(hx', hy', hz')``, a point in the box frame
(``z_b`` above its bottom) moves to::

    x' = x hx'/hx  if |x| <= hx  else  x + sign(x) (hx' - hx)        (same for y)
    z_b' = z_b hz'/hz  if 0 <= z_b <= 2 hz,   z_b + 2 (hz' - hz)  above,   z_b  below

blended with weight ``w = max(0, 1 - d_xy / falloff)`` by its horizontal distance ``d_xy`` outside
the original footprint, so the deformation is continuous and vanishes away from the box. The human's
contacts stay those it had on the original terrain; non-penetration, anchoring and landing act on
the new terrain.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from meshmimic_envs.errors import InvalidTerrain
from meshmimic_envs.human import HumanMotion
from meshmimic_envs.retarget.config import RetargetCfg
from meshmimic_envs.retarget.retarget import RetargetResult, retarget_detailed


def _deform_box(points: np.ndarray, old, new, falloff: float) -> np.ndarray:
    rot = old.rotation
    local = (points - np.asarray(old.center)) @ rot  # box frame, origin at the old centre
    hx, hy, hz = old.half_extents
    nx, ny, nz = new.half_extents
    moved = local.copy()
    for a, (h0, h1) in enumerate(((hx, nx), (hy, ny))):
        inside = np.abs(local[:, a]) <= h0
        moved[:, a] = np.where(
            inside, local[:, a] * h1 / h0, local[:, a] + np.sign(local[:, a]) * (h1 - h0)
        )
    zb = local[:, 2] + hz  # height above the old bottom
    zb_new = np.where(zb < 0, zb, np.where(zb <= 2 * hz, zb * nz / hz, zb + 2 * (nz - hz)))
    moved[:, 2] = zb_new - hz
    world = moved @ rot.T + np.asarray(
        old.center
    )  # the bottom stays put, so the old centre is the reference
    outside = np.maximum(np.abs(local[:, :2]) - np.array([hx, hy]), 0.0)
    w = np.clip(1.0 - np.linalg.norm(outside, axis=1) / falloff, 0.0, 1.0)
    return points + w[:, None] * (world - points)


def deform_points(
    points: np.ndarray, terrain_old, terrain_new, *, falloff: float = 0.3
) -> np.ndarray:
    """``points`` (N, 3) moved by the deformation taking ``terrain_old``'s boxes to
    ``terrain_new``'s."""
    if len(terrain_old.boxes) != len(terrain_new.boxes):
        raise InvalidTerrain(
            f"deform_points: terrains have {len(terrain_old.boxes)} and "
            f"{len(terrain_new.boxes)} boxes; augmentation resizes boxes, it does not add them"
        )
    out = np.asarray(points, dtype=float).reshape(-1, 3)
    for old, new in zip(terrain_old.boxes, terrain_new.boxes, strict=True):
        if old != new:
            out = _deform_box(out, old, new, falloff)
    return out


def retarget_augmented(
    motion: HumanMotion,
    terrain,
    cfg: RetargetCfg | None = None,
    *,
    box_index: int,
    height: float | None = None,
    scale=None,
    frames: tuple[int, int | None] | None = None,
    falloff: float = 0.3,
) -> tuple[RetargetResult, object]:
    """Retarget ``motion`` (recorded on ``terrain``) onto ``terrain.resized(box_index, height,
    scale)``.

    Returns the result and the resized terrain (metrics of the result are to be taken on the
    latter).
    """
    new = terrain.resized(box_index, height=height, scale=scale)
    result = retarget_detailed(
        motion,
        new,
        cfg,
        frames=frames,
        human_terrain=terrain,
        deform_points=partial(deform_points, terrain_old=terrain, terrain_new=new, falloff=falloff),
    )
    return result, new
