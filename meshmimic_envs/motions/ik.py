"""Kinematics of authored and edited motions: elementary rotations and analytic two-bone IK."""

from __future__ import annotations

import numpy as np


def rot_z(a: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` about z by angles ``a`` (...), rad."""
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def rot_y(a: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` about y by angles ``a`` (...), rad."""
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2
    )


def rot_x(a: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` about x by angles ``a`` (...), rad."""
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2
    )


def two_bone_ik(
    root: np.ndarray,
    target: np.ndarray,
    l1: float | np.ndarray,
    l2: float | np.ndarray,
    pole: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Analytic two-bone IK: ``(mid, end)`` joints, each ``(T, 3)``, for a chain
    ``root -l1- mid -l2- end`` (``l1``, ``l2`` in m: floats, or ``(T, 1)`` per-frame lengths).

    With ``d = |target - root|`` clamped to ``[|l1 - l2|, l1 + l2]`` (times 1 -/+ 1e-6), ``u`` the
    unit vector to the target and ``w`` the unit component of ``pole`` normal to ``u``, the law of
    cosines gives ``mid = root + a u + b w`` with ``a = (l1^2 - l2^2 + d^2) / (2 d)``,
    ``b = sqrt(l1^2 - a^2)``, and ``end = root + d u``: bone lengths are exact, the end misses the
    target only when out of reach.
    """
    diff = target - root
    dist = np.linalg.norm(diff, axis=-1, keepdims=True)
    u = diff / np.maximum(dist, 1e-12)
    d = np.clip(dist, abs(l1 - l2) + 1e-6, (l1 + l2) * (1 - 1e-6))
    w = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    w = w / np.maximum(np.linalg.norm(w, axis=-1, keepdims=True), 1e-12)
    a = (l1**2 - l2**2 + d**2) / (2 * d)
    b = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    return root + a * u + b * w, root + d * u
