"""The fixed data of the kinematic-consistency problem (:class:`~.losses.Problem`) of a capture:
the valid frames' cameras and keypoints (:func:`build_problem`), and the activations refreshed
between optimisation rounds: contact pairs (:func:`set_contacts`), the body points tested for
penetration (:func:`set_pen`) and the snapped and held feet (:func:`set_feet`).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

from meshmimic_envs.reconstruct.backproject import mask_box, pixel_rays
from meshmimic_envs.reconstruct.config import ReconstructCfg
from meshmimic_envs.reconstruct.contact import contact_pixels
from meshmimic_envs.reconstruct.losses import Problem

FOOT_PARTS = ("left_foot", "right_foot")


def _t(x, dtype=torch.float64) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=dtype)


def build_problem(bundle, valid_idx: np.ndarray, cfg: ReconstructCfg) -> Problem:
    """The fixed data of the valid frames (no correspondences, contacts or SDF yet)."""
    kp_idx = [bundle.joint_names.index(n) for n in bundle.keypoint_joints]
    smooth_idx = sorted(set(kp_idx)) or list(range(len(bundle.joint_names)))
    c2w = bundle.cam_to_world[valid_idx]
    return Problem(
        intrinsics=_t(bundle.intrinsics),
        cam_rot=_t(c2w[:, :3, :3]),
        cam_pos=_t(c2w[:, :3, 3]),
        times=_t(valid_idx / bundle.fps),
        kp_cam=_t(bundle.joints_cam[valid_idx][:, kp_idx]),
        kp_2d=_t(bundle.keypoints_2d[valid_idx]),
        kp_conf=_t(bundle.keypoint_conf[valid_idx]),
        smooth_cam=_t(bundle.joints_cam[valid_idx][:, smooth_idx]),
    )


def world_of(q_cam: np.ndarray, tau: np.ndarray, s: float, c2w: np.ndarray) -> np.ndarray:
    """``s c + R (q + tau)`` for ``q_cam (V, N, 3)``: world metres."""
    return s * c2w[:, None, :3, 3] + np.einsum("vij,vnj->vni", c2w[:, :3, :3], q_cam + tau[:, None])


def foot_points(bundle) -> dict[str, np.ndarray]:
    """Surface point indices of each foot (from ``surface_part``, else nearest to the ankle/toe
    joints)."""
    out = {}
    if bundle.surface_part is not None:
        for name in FOOT_PARTS:
            if name in bundle.surface_part_names:
                out[name] = np.flatnonzero(
                    bundle.surface_part == bundle.surface_part_names.index(name)
                )
        if out:
            return out
    t0 = int(np.flatnonzero(bundle.frame_valid)[0])
    joints = bundle.joints_cam[t0]
    owner = cKDTree(joints).query(bundle.surface_cam[t0])[1]
    for side in ("left", "right"):
        idx = [
            bundle.joint_names.index(bundle.parts[p])
            for p in (f"{side}_ankle", f"{side}_toe")
            if p in bundle.parts
        ]
        if idx:
            out[f"{side}_foot"] = np.flatnonzero(np.isin(owner, idx))
    return out


def set_contacts(pb: Problem, bundle, valid_idx, tau, s, cfg) -> int:
    """Pair contact pixels with the nearest body surface points after alignment; returns the pair
    count."""
    h, w = bundle.image_size
    rays = pixel_rays(bundle.intrinsics, h, w)
    frames, bodies, scenes, gaps = [], [], [], []
    focal = float(np.mean(np.diag(bundle.intrinsics)[:2]))
    # the band, its filters and the dilated exclusion region reach this far from the mask, so the
    # crop gives the same pixels as the whole image
    pad = 2 * cfg.contact_band_px + cfg.edge_exclusion_px + 2
    for i, t in enumerate(valid_idx):
        box = mask_box(bundle.mask[t], pad)
        if box is None:
            continue
        depth = bundle.depth[t][box].astype(np.float64)
        px = contact_pixels(
            bundle.mask[t][box],
            depth,
            band_px=cfg.contact_band_px,
            edge_rel=cfg.depth_edge_rel,
            exclusion_px=cfg.edge_exclusion_px,
        )
        if not px.any():
            continue
        c2w = bundle.cam_to_world[t]
        x_cam = rays[box][px] * depth[px][:, None]
        x_w = x_cam @ c2w[:3, :3].T + c2w[:3, 3]
        q = bundle.surface_cam[t]
        body_w = s * c2w[:3, 3] + (q + tau[i]) @ c2w[:3, :3].T
        d, j = cKDTree(body_w).query(s * x_w)
        keep = np.flatnonzero(d < cfg.contact_max_dist)
        if len(keep) > cfg.contact_per_frame:
            keep = keep[np.argsort(d[keep])[: cfg.contact_per_frame]]
        frames.append(np.full(len(keep), i))
        bodies.append(q[j[keep]])
        scenes.append(x_w[keep])
        gaps.append(cfg.contact_gap_px * s * x_cam[keep, 2] / focal)  # pixel footprint, m
    if frames:
        pb.ct_frame = _t(np.concatenate(frames), torch.long)
        pb.ct_body, pb.ct_scene_w = _t(np.concatenate(bodies)), _t(np.concatenate(scenes))
        pb.ct_gap = _t(np.concatenate(gaps))
        if cfg.contact_plane and pb.sdf is not None:
            # the fitted scene's normal at each contact point (unit SDF gradient near its surface)
            x_m = s * pb.ct_scene_w.numpy()
            dist, grad = pb.sdf(x_m * (pb.sdf_scale / s))
            norm = np.linalg.norm(grad, axis=1, keepdims=True)
            ok = (np.abs(dist) * (s / pb.sdf_scale) < cfg.contact_max_dist) & (norm[:, 0] > 0.5)
            pb.ct_normal = _t(np.where(ok[:, None], grad / np.maximum(norm, 1e-12), 0.0))
    return len(pb.ct_frame)


def set_pen(
    pb: Problem,
    bundle,
    valid_idx,
    tau,
    s,
    cfg,
    *,
    deepest: float | None = None,
    always: np.ndarray | None = None,
) -> int:
    """Body surface points (``pen_points`` per frame) within ``pen_active`` of the surface enter
    L_pen; with ``deepest`` (m) not those already deeper than it (a conflict between the pose and
    the scene that moving the whole body would not resolve), except the surface points
    ``always`` (indices into the bundle's surface points: the feet, which stand on the
    terrain)."""
    if pb.sdf is None:
        return 0
    n_surf = bundle.surface_cam.shape[1]
    sel = np.unique(np.linspace(0, n_surf - 1, min(cfg.pen_points, n_surf)).round().astype(int))
    if always is not None:
        sel = np.union1d(sel, always)
    q = bundle.surface_cam[valid_idx][:, sel]
    p = world_of(q, tau, s, bundle.cam_to_world[valid_idx])
    phi = pb.sdf(p.reshape(-1, 3) * (pb.sdf_scale / s))[0].reshape(p.shape[:2]) * (s / pb.sdf_scale)
    # a TSDF reads +truncation everywhere farther than it: such points are not near
    near = phi < min(cfg.pen_active, cfg.tsdf_truncation - cfg.tsdf_voxel)
    if deepest is not None:
        near &= (phi > -deepest) | (np.isin(sel, always)[None] if always is not None else False)
    pb.pen_frame = _t(np.nonzero(near)[0], torch.long)
    pb.pen_body = _t(q[near])
    return int(near.sum())


def set_feet(pb: Problem, bundle, valid_idx, tau, s, cfg, feet: dict) -> int:
    """Activate foot snapping where a foot's lowest point lies within ``foot_snap_dist`` of the
    surface, and holding between consecutive valid frames that both snap that foot (the lowest
    point of the first frame, the same surface point in both)."""
    if pb.sdf is None:
        return 0
    c2w = bundle.cam_to_world[valid_idx]
    frames, bodies = [], []
    pairs_a, pairs_b, body_a, body_b = [], [], [], []
    consecutive = np.diff(valid_idx) == 1
    for idx in feet.values():
        if len(idx) == 0:
            continue
        q = bundle.surface_cam[valid_idx][:, idx]
        p = world_of(q, tau, s, c2w)
        phi = pb.sdf(p.reshape(-1, 3) * (pb.sdf_scale / s))[0].reshape(p.shape[:2]) * (
            s / pb.sdf_scale
        )
        low = np.argmin(phi, axis=1)
        near = np.abs(phi[np.arange(len(low)), low]) < cfg.foot_snap_dist
        frames.append(np.flatnonzero(near))
        bodies.append(q[near, low[near]])
        held = np.flatnonzero(near[:-1] & near[1:] & consecutive)
        pairs_a.append(held)
        pairs_b.append(held + 1)
        body_a.append(q[held, low[held]])
        body_b.append(q[held + 1, low[held]])
    if frames:
        pb.ft_frame = _t(np.concatenate(frames), torch.long)
        pb.ft_body = _t(np.concatenate(bodies))
        pb.fs_frame_a = _t(np.concatenate(pairs_a), torch.long)
        pb.fs_frame_b = _t(np.concatenate(pairs_b), torch.long)
        pb.fs_body_a, pb.fs_body_b = _t(np.concatenate(body_a)), _t(np.concatenate(body_b))
    return len(pb.ft_frame)


def support_points(
    bundle, valid_idx, tau, s, feet: dict, speed: float, smooth_frames: float = 3.0
) -> np.ndarray:
    """``(M, 3)`` world points (m) where a foot rests: per foot and valid frame its lowest surface
    point, smoothed in time (Gaussian, ``smooth_frames`` frames: after the alignment alone the
    camera jitter moves the world body by centimetres a frame), where that smoothed point moves
    slower than ``speed`` (m/s); the evidence of a top that the camera did not see."""
    c2w = bundle.cam_to_world[valid_idx]
    times = valid_idx / bundle.fps
    out = []
    for idx in feet.values():
        if len(idx) == 0 or len(valid_idx) < 3:
            continue
        p = world_of(bundle.surface_cam[valid_idx][:, idx], tau, s, c2w)  # (V, F, 3)
        low = p[np.arange(len(p)), np.argmin(p[..., 2], axis=1)]  # (V, 3)
        low = gaussian_filter1d(low, smooth_frames, axis=0, mode="nearest")
        v = np.linalg.norm(np.diff(low, axis=0), axis=1) / np.diff(times)
        slow = np.zeros(len(low), bool)
        slow[:-1] |= v < speed
        slow[1:] |= v < speed
        out.append(low[slow])
    return np.concatenate(out) if out else np.zeros((0, 3))
