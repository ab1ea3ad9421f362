"""The body proxy a synthetic capture renders: :mod:`meshmimic_envs.human.surface` capsules and
points.

Thin adapters that put the proxy's capsules and surface points into the arrays the renderer and the
bundle use: capsule end points ``(T, B, 2, 3)`` and radii ``(B,)`` in metres; surface points ``(T,
S, 3)`` with outward unit normals and the index of the capsule (body part) each point lies on.
"""

from __future__ import annotations

import numpy as np

from meshmimic_envs.human.surface import SURFACE_BONES, body_surface_points, capsules


def body_capsules(motion) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """``(ends (T, B, 2, 3) m, radius (B,) m, names (B,))`` of the capsule proxy of ``motion``."""
    caps = capsules(motion)
    return (
        np.stack([caps.start, caps.end], axis=2),
        np.asarray(caps.radius, float),
        tuple(caps.names),
    )


def body_surface(
    motion, *, points_per_bone: int = 32
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
    """``(points (T, S, 3), normals (T, S, 3), part (S,), part_names)`` on the proxy of ``motion``,
    metres."""
    points, normals, part = body_surface_points(motion, points_per_bone=points_per_bone)
    return points, normals, np.asarray(part, int), SURFACE_BONES


def outer_surface_mask(
    motion, points: np.ndarray, part: np.ndarray, tol: float = 1e-3
) -> np.ndarray:
    """``(T, S)`` bool: the point is not inside another capsule (deeper than ``tol`` m), i.e. on the
    body's outer surface, as a body model's mesh vertices would be."""
    caps = capsules(motion)
    out = np.ones(points.shape[:2], bool)
    for b in range(len(caps.radius)):
        a, ab = caps.start[:, b, None], (caps.end[:, b] - caps.start[:, b])[:, None]
        ap = points - a
        u = np.clip(np.sum(ap * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
        d = np.linalg.norm(ap - u[..., None] * ab, axis=-1) - caps.radius[b]
        out &= (d >= -tol) | (part == b)[None]
    return out
