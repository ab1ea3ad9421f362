"""Chamfer distance between point sets: the scene-reconstruction metric.

``CD(A, B) = 1/2 (mean_{a in A} min_{b in B} |a - b| + mean_{b in B} min_{a in A} |a - b|)`` in
metres (the symmetric mean of the two directed mean nearest-neighbour distances, not squared), with
nearest neighbours from scipy's KD-tree.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from meshmimic_envs.errors import InvalidTerrain


def _cloud(points: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise InvalidTerrain(
            f"chamfer_distance: {name} must have shape (N, 3) with N >= 1, got {p.shape}"
        )
    if not np.isfinite(p).all():
        raise InvalidTerrain(f"chamfer_distance: {name} holds NaN or inf")
    return p


def directed_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (N,) from each point of ``a`` (N, 3) to its nearest neighbour in ``b`` (M, 3), m."""
    return cKDTree(_cloud(b, "b")).query(_cloud(a, "a"), k=1)[0]


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean Chamfer distance (m) between point sets ``a`` (N, 3) and ``b`` (M, 3)."""
    return 0.5 * float(directed_distances(a, b).mean() + directed_distances(b, a).mean())
