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


def keypoint_translations(
    kp_cam: np.ndarray,
    kp_2d: np.ndarray,
    kp_conf: np.ndarray,
    intrinsics: np.ndarray,
    *,
    huber_px: float = 10.0,
    iters: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame body translation from the keypoints alone (translation-only PnP), metres.

    The body's joints ``J_k`` (camera frame, m; pose and size known) plus ``t`` should project onto
    the keypoints ``u_k``. A linear start (``(u_k - c) / f (Z_k + t_z) = X_k + t_x``, likewise in
    y), then Gauss-Newton on the pixel residuals ``pi(J_k + t) - u_k`` with Huber weights
    (outlier keypoints). The linear form alone is biased: its regressor holds the keypoint noise
    (errors in variables), which shrinks the body's distance (by 27 mm at 1 px of noise and 31 cm
    at 4 px, 3.5 m away); the pixel residual has the noise only in the observation. The depth of
    ``t`` comes from the body's known size in pixels, whatever the depth scale and the error along
    the viewing ray. Returns ``(tau (V, 3), ok (V,))``; ``ok`` is False where fewer than 3
    keypoints are usable (tau 0 there).
    """
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    a = (kp_2d[..., 0] - cx) / fx  # (V, K)
    b = (kp_2d[..., 1] - cy) / fy
    v_n, k_n = a.shape
    conf = np.asarray(kp_conf, float)
    usable = (conf > 0).sum(1) >= 3
    rows = np.zeros((v_n, 2 * k_n, 3))
    rows[:, :k_n, 0], rows[:, :k_n, 2] = 1.0, -a
    rows[:, k_n:, 1], rows[:, k_n:, 2] = 1.0, -b
    rhs = np.concatenate(
        [a * kp_cam[..., 2] - kp_cam[..., 0], b * kp_cam[..., 2] - kp_cam[..., 1]], axis=1
    )
    ww = np.concatenate([conf, conf], axis=1)[..., None]
    lhs = np.einsum("vki,vkj->vij", rows * ww, rows) + 1e-9 * np.eye(3)
    t = np.linalg.solve(lhs, np.einsum("vki,vk->vi", rows * ww, rhs)[..., None])[..., 0]
    for _ in range(iters):
        cam = kp_cam + t[:, None]
        z = np.maximum(cam[..., 2], 0.05)
        ru = fx * cam[..., 0] / z + cx - kp_2d[..., 0]
        rv = fy * cam[..., 1] / z + cy - kp_2d[..., 1]
        err = np.hypot(ru, rv)
        w = conf * np.minimum(1.0, huber_px / np.maximum(err, 1e-9))
        jac = np.zeros((v_n, k_n, 2, 3))
        jac[..., 0, 0] = fx / z
        jac[..., 0, 2] = -fx * cam[..., 0] / z**2
        jac[..., 1, 1] = fy / z
        jac[..., 1, 2] = -fy * cam[..., 1] / z**2
        res = np.stack([ru, rv], axis=-1)
        jtj = np.einsum("vk,vkai,vkaj->vij", w, jac, jac) + 1e-9 * np.eye(3)
        jtr = np.einsum("vk,vkai,vka->vi", w, jac, res)
        t = t - np.linalg.solve(jtj, jtr[..., None])[..., 0]
    tau, ok = np.zeros((v_n, 3)), np.zeros(v_n, bool)
    tau[usable], ok[usable] = t[usable], True
    return tau, ok


def depth_ratio_scale(
    surface_cam: list,
    tau: np.ndarray,
    depth: list,
    mask: list,
    intrinsics: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame scale hypotheses ``s_t`` (metres per unit) from the visible body points.

    Each camera-facing body point ``q + tau_t`` (m) is projected into frame ``t``; where it lands
    on a person pixel with depth ``d`` (units), ``z / d`` is one sample of the scale. Points hidden
    behind the scene fall off the mask and give none, so an occluder does not bias the ratio (a
    median of all facing points against all person pixels does when a box hides the legs).
    Returns ``(s_t (V,), samples (V,))``; ``s_t`` is NaN where fewer than 10 samples exist.
    """
    out, count = np.full(len(tau), np.nan), np.zeros(len(tau), int)
    for i, (q, d, m) in enumerate(zip(surface_cam, depth, mask, strict=True)):
        p = q + tau[i]
        p = p[p[:, 2] > 0.1]
        if len(p) == 0:
            continue
        uvw = p @ intrinsics.T
        u = np.round(uvw[:, 0] / uvw[:, 2]).astype(int)
        v = np.round(uvw[:, 1] / uvw[:, 2]).astype(int)
        h, w = m.shape
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        u, v, z = u[inside], v[inside], p[inside, 2]
        hit = m[v, u] & (d[v, u] > 0)
        count[i] = int(hit.sum())
        if count[i] >= 10:
            out[i] = float(np.median(z[hit] / d[v[hit], u[hit]]))
    return out, count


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


def visible_points(
    points_cam: np.ndarray,
    candidates: np.ndarray,
    intrinsics: np.ndarray,
    image_size: tuple[int, int],
    *,
    depth: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    scale: float = 1.0,
    cell_px: int = 3,
    self_tol: float = 0.05,
    scene_tol: float = 0.1,
) -> np.ndarray:
    """``(S,)`` bool: the ``candidates`` among one frame's body points ``points_cam (S, 3)`` (m)
    that the camera sees.

    A z-buffer of the candidates on cells of ``cell_px`` pixels keeps the points within
    ``self_tol`` of their cell's nearest one: a facing point behind another limb is hidden (in a
    climbing pose up to half the facing points, 30-40 cm behind the limb in front, which biased
    every depth comparison towards the camera by as much). With ``depth`` (units, times ``scale``
    m per unit) and ``mask``, a point is also dropped where its pixel is not the person's and
    holds something nearer than the point by ``scene_tol`` (a box in front), or no depth at all
    (an occluder that removed the pixel): such a point has no pixel to pair with.
    """
    h, w = image_size
    out = np.zeros(len(points_cam), bool)
    idx = np.flatnonzero(candidates & (points_cam[:, 2] > 0.1))
    if len(idx) == 0:
        return out
    p = points_cam[idx]
    uvw = p @ intrinsics.T
    u = np.round(uvw[:, 0] / uvw[:, 2]).astype(int)
    v = np.round(uvw[:, 1] / uvw[:, 2]).astype(int)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    idx, p, u, v = idx[inside], p[inside], u[inside], v[inside]
    cols = w // cell_px + 1
    cell = (v // cell_px) * cols + u // cell_px
    zmin = np.full((h // cell_px + 1) * cols, np.inf)
    np.minimum.at(zmin, cell, p[:, 2])
    keep = p[:, 2] <= zmin[cell] + self_tol
    if depth is not None and mask is not None:
        d = scale * depth[v, u].astype(np.float64)
        keep &= (d > 0) & (mask[v, u] | (d > p[:, 2] - scene_tol))
    out[idx[keep]] = True
    return out
