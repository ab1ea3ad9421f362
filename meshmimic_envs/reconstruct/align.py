"""Joint human-scene alignment: per-frame body translations and one global scene scale.

The body (metric, camera frame) keeps its pose and shape; its translation ``tau_t`` and the scale
``s`` (metres per scene unit) minimise ``L_align``: the 2D reprojection of the body joints against
the detected keypoints (which fixes the body's distance through its known size) plus the symmetric
Chamfer distance between the camera-facing body points (normal within ``facing_angle_deg`` of the
direction to the camera) and the person's depth points scaled by ``s`` (which fixes ``s``).
Correspondences are nearest neighbours (KD-tree), refreshed between L-BFGS runs.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch
from scipy.spatial import cKDTree

from meshmimic_envs.reconstruct.losses import Problem
from meshmimic_envs.reconstruct.optimize import minimize


def facing_mask(surface_cam: np.ndarray, normals_cam: np.ndarray, angle_deg: float) -> np.ndarray:
    """``(V, S)`` bool: the outward normal lies within ``angle_deg`` of the way to the camera."""
    to_cam = -surface_cam / np.linalg.norm(surface_cam, axis=-1, keepdims=True)
    return np.sum(normals_cam * to_cam, axis=-1) > np.cos(np.radians(angle_deg))


def initial_scale(person_depth: list, surface_cam: np.ndarray, facing: np.ndarray) -> float:
    """Median over frames of (median depth of the facing body points, m) / (median person depth,
    units).

    ``person_depth[i]`` holds the depths (units) of frame ``i``'s person pixels.
    """
    ratios = []
    for i, d in enumerate(person_depth):
        if len(d) >= 5 and facing[i].any():
            ratios.append(np.median(surface_cam[i, facing[i], 2]) / max(np.median(d), 1e-9))
    return float(np.median(ratios)) if ratios else 1.0


def chamfer_pairs(
    tau: np.ndarray,
    s: float,
    body_cam: list,
    person_cam: list,
    max_dist: float,
    body_visible: list | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nearest-neighbour pairs in both directions between body points + ``tau[i]`` and ``s
    person_cam[i]``.

    Body -> person pairs start from ``body_cam[i]`` (the camera-facing points); person -> body pairs
    end on ``body_visible[i]`` (default ``body_cam``): every point that could be seen, since a depth
    pixel at a grazing angle lies on the body where its normal is far from the view direction.

    Returns ``(frame (M,), body point (M, 3) m without tau, person point (M, 3) units, direction
    (M,))`` with direction 0 = body -> person and 1 = person -> body; pairs farther than
    ``max_dist`` m are dropped.
    """
    body_visible = body_cam if body_visible is None else body_visible
    frames, bodies, scenes, dirs = [], [], [], []
    for i, (b, bv, p) in enumerate(zip(body_cam, body_visible, person_cam, strict=True)):
        if len(b) == 0 or len(p) == 0 or len(bv) == 0:
            continue
        ps = s * p
        d0, j0 = cKDTree(ps).query(b + tau[i])
        d1, j1 = cKDTree(bv + tau[i]).query(ps)
        k0, k1 = d0 < max_dist, d1 < max_dist
        frames += [np.full(k0.sum(), i), np.full(k1.sum(), i)]
        bodies += [b[k0], bv[j1[k1]]]
        scenes += [p[j0[k0]], p[k1]]
        dirs += [np.zeros(k0.sum(), int), np.ones(k1.sum(), int)]
    if not frames:
        return np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, int)
    return (
        np.concatenate(frames),
        np.concatenate(bodies),
        np.concatenate(scenes),
        np.concatenate(dirs),
    )


def set_chamfer(pb: Problem, pairs) -> None:
    """Store Chamfer pairs into ``pb``."""
    f, b, p, d = pairs
    pb.ch_frame = torch.as_tensor(f, dtype=torch.long)
    pb.ch_body = torch.as_tensor(b, dtype=torch.float64)
    pb.ch_scene = torch.as_tensor(p, dtype=torch.float64)
    pb.ch_dir = torch.as_tensor(d, dtype=torch.long)


def align(
    pb: Problem,
    body_cam: list,
    person_cam: list,
    tau0: np.ndarray,
    s0: float,
    cfg,
    *,
    body_visible: list | None = None,
    outer_iters: int | None = None,
) -> tuple[np.ndarray, float]:
    """Alternate Chamfer correspondences and L-BFGS on ``L_align``; returns ``(tau (V, 3), s)``."""
    tau, s = np.asarray(tau0, float).copy(), float(s0)
    cfg = replace(
        cfg, l_a=1.0
    )  # the alignment stage always minimises L_align, whatever the later weight
    for _ in range(cfg.align_outer_iters if outer_iters is None else outer_iters):
        set_chamfer(
            pb, chamfer_pairs(tau, s, body_cam, person_cam, cfg.chamfer_max_dist, body_visible)
        )
        tau, s = minimize(tau, s, pb, cfg, terms=("align",), iters=cfg.lbfgs_iters)
    return tau, s
