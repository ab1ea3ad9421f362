"""The body proxy a synthetic capture renders: capsules per bone and surface points sampled on them.

Uses :mod:`meshmimic_envs.human.surface` when it is installed (the project's body surface proxy); until then a
small capsule model of the 53-joint mocap skeleton stands in, with the same outputs: capsule end points
``(T, B, 2, 3)`` and radii ``(B,)`` in metres, and surface points ``(T, S, 3)`` with outward unit normals and the
index of the joint each point belongs to.
"""

from __future__ import annotations

import numpy as np

from meshmimic_envs.errors import InvalidMotion

# (joint a, joint b, radius m) of the 53-joint mocap skeleton; a stand-in for human.surface.
_MOCAP53_BONES: tuple[tuple[str, str, float], ...] = (
    ("Hips", "Spine", 0.13), ("Spine", "Spine1", 0.13), ("Spine1", "Neck", 0.12), ("Neck", "Head", 0.1),
    ("LeftUpLeg", "RightUpLeg", 0.1),
    *((f"{s}Shoulder", f"{s}Arm", 0.06) for s in ("Left", "Right")),
    *((f"{s}Arm", f"{s}ForeArm", 0.05) for s in ("Left", "Right")),
    *((f"{s}ForeArm", f"{s}Hand", 0.04) for s in ("Left", "Right")),
    *((f"{s}Hand", f"{s}HandMiddle1", 0.035) for s in ("Left", "Right")),
    *((f"{s}UpLeg", f"{s}Leg", 0.08) for s in ("Left", "Right")),
    *((f"{s}Leg", f"{s}Foot", 0.055) for s in ("Left", "Right")),
    *((f"{s}Foot", f"{s}ToeBase", 0.045) for s in ("Left", "Right")),
)


def body_capsules(motion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Capsules of ``motion``: ``(ends (T, B, 2, 3) m, radius (B,) m, joint (B,) index of end a)``."""
    try:
        from meshmimic_envs.human import surface  # type: ignore[attr-defined]
    except ImportError:
        surface = None
    if surface is not None and hasattr(surface, "body_capsules"):
        out = surface.body_capsules(motion)
        if isinstance(out, tuple) and len(out) >= 2:
            ends, radius = np.asarray(out[0], float), np.asarray(out[1], float)
            joint = np.asarray(out[2], int) if len(out) > 2 else np.zeros(len(radius), int)
            if ends.ndim == 4 and ends.shape[2] == 2:
                return ends, radius, joint
    names = motion.joint_names
    missing = [n for bone in _MOCAP53_BONES for n in bone[:2] if n not in names]
    if missing:
        raise InvalidMotion(f"{motion.source}: the capsule proxy needs joints {sorted(set(missing))}")
    ia = np.array([names.index(a) for a, _, _ in _MOCAP53_BONES])
    ib = np.array([names.index(b) for _, b, _ in _MOCAP53_BONES])
    ends = np.stack([motion.positions[:, ia], motion.positions[:, ib]], axis=2)
    radius = np.array([r for _, _, r in _MOCAP53_BONES])
    # A point on bone (a, b) belongs to the child joint b for limbs, so foot points belong to the foot.
    return ends, radius, ib


def capsule_surface(ends: np.ndarray, radius: np.ndarray, bone_joint: np.ndarray, *, spacing: float = 0.04,
                    seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points on the capsules' surfaces with fixed per-capsule parameters (same points every frame).

    Per capsule about ``area / spacing^2`` points, split between the cylinder (``2 pi r L``) and the two
    hemispherical caps (``4 pi r^2``) by area. Returns ``(points (T, S, 3), normals (T, S, 3), joint (S,))``.
    """
    rng = np.random.default_rng(seed)
    a, b = ends[:, :, 0], ends[:, :, 1]  # (T, B, 3)
    axis = b - a
    length = np.linalg.norm(axis, axis=-1).mean(axis=0)  # (B,)
    pts, nrm, jnt = [], [], []
    for k in range(len(radius)):
        r, ell = radius[k], length[k]
        n_cyl = max(4, int(2 * np.pi * r * ell / spacing**2))
        n_cap = max(4, int(4 * np.pi * r * r / spacing**2))
        u = np.concatenate([rng.uniform(0, 1, n_cyl), np.full(n_cap, np.nan)])
        d = rng.normal(size=(n_cyl + n_cap, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        ax = axis[:, k]  # (T, 3)
        ax_len = np.linalg.norm(ax, axis=-1, keepdims=True)
        ez = np.where(ax_len > 1e-9, ax / np.maximum(ax_len, 1e-9), [0.0, 0.0, 1.0])
        helper = np.where(np.abs(ez[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
        ex = np.cross(helper, ez)
        ex /= np.linalg.norm(ex, axis=-1, keepdims=True)
        ey = np.cross(ez, ex)
        # local (ex, ey, ez) coordinates: cylinder normals have no ez part; caps keep the sphere direction
        local = d.copy()
        cyl = ~np.isnan(u)
        local[cyl, 2] = 0.0
        local[cyl] /= np.linalg.norm(local[cyl], axis=1, keepdims=True)
        normal = (local[None, :, 0:1] * ex[:, None] + local[None, :, 1:2] * ey[:, None]
                  + local[None, :, 2:3] * ez[:, None])  # (T, n, 3)
        along = np.where(cyl, u, (d[:, 2] > 0).astype(float))  # cap centre at a (0) or b (1)
        centre = a[:, k, None] + along[None, :, None] * ax[:, None]
        pts.append(centre + r * normal)
        nrm.append(normal)
        jnt.append(np.full(len(u), bone_joint[k]))
    return np.concatenate(pts, axis=1), np.concatenate(nrm, axis=1), np.concatenate(jnt)


def body_surface(motion, *, spacing: float = 0.04, seed: int = 0):
    """``(points (T, S, 3), normals (T, S, 3), joint (S,))`` on the body proxy of ``motion``, metres."""
    try:
        from meshmimic_envs.human import surface  # type: ignore[attr-defined]
    except ImportError:
        surface = None
    if surface is not None and hasattr(surface, "body_surface_points"):
        points, normals, part_ids = surface.body_surface_points(motion)
        points, normals = np.asarray(points, float), np.asarray(normals, float)
        if points.ndim == 3 and points.shape == normals.shape:
            return points, normals, np.asarray(part_ids, int).reshape(-1)[: points.shape[1]]
    ends, radius, joint = body_capsules(motion)
    return capsule_surface(ends, radius, joint, spacing=spacing, seed=seed)
