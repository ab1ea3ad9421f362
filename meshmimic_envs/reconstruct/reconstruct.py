"""``reconstruct(bundle, cfg) -> (HumanMotion, Terrain, report)``: metric, world-aligned human and
scene.

Stages (MeshMimic, Sec. 3.1-3.2):

1. back-project the depth maps; split person and background points by the mask (edge pixels
dropped);
2. joint human-scene alignment (:mod:`~meshmimic_envs.reconstruct.align`): per-frame body
translation and
   one global scene scale from 2D reprojection + symmetric Chamfer;
3. the terrain from the metric background cloud: planar primitives (:func:`terrain.fit_terrain`) and
a TSDF
   (:class:`terrain.TSDF`);
4. kinematic-consistency optimisation over translations and scale:
   ``L = l_a L_align + l_c L_contact + l_p L_pen + l_s L_smooth + l_f L_foot``
   (:mod:`~meshmimic_envs.reconstruct.losses`), contact pixels from the depth-edge band
   (:mod:`~meshmimic_envs.reconstruct.contact`), foot snapping only for feet already near the
   surface;
5. world joints of every frame (dropped frames linearly interpolated in time).
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
import torch
from scipy.spatial import cKDTree

from meshmimic_envs.errors import InvalidCapture, InvalidTerrain
from meshmimic_envs.human.motion import HumanMotion
from meshmimic_envs.reconstruct.align import (
    align,
    chamfer_pairs,
    facing_mask,
    initial_scale,
    set_chamfer,
)
from meshmimic_envs.reconstruct.backproject import pixel_rays, split_clouds
from meshmimic_envs.reconstruct.config import ReconstructCfg
from meshmimic_envs.reconstruct.contact import contact_pixels
from meshmimic_envs.reconstruct.losses import Problem
from meshmimic_envs.reconstruct.optimize import evaluate, minimize

Mode = Literal["raw", "align", "full"]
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


def scene_bounds(joints_w: np.ndarray, cfg: ReconstructCfg) -> np.ndarray:
    """``(2, 3)`` region of the scene to reconstruct: the person's bounds grown by the margins,
    metres."""
    lo, hi = joints_w.reshape(-1, 3).min(0), joints_w.reshape(-1, 3).max(0)
    lo[:2] -= cfg.scene_margin
    hi[:2] += cfg.scene_margin
    lo[2], hi[2] = min(lo[2], 0.0) - 0.3, hi[2] + cfg.scene_top
    return np.stack([lo, hi])


def build_scene(
    points_w: np.ndarray, normals_w: np.ndarray, bounds: np.ndarray, cfg: ReconstructCfg, name: str
):
    """Terrain primitives and TSDF of the metric background cloud inside ``bounds`` (2, 3)."""
    from meshmimic_envs.terrain import TSDF, Terrain, fit_terrain

    inside = np.all((points_w >= bounds[0]) & (points_w <= bounds[1]), axis=1)
    points_w, normals_w = points_w[inside], normals_w[inside]
    if len(points_w) < 10:
        raise InvalidCapture(
            f"{name}: the background cloud has only {len(points_w)} points near the person"
        )
    try:
        terrain = fit_terrain(points_w, normals_w)
    except InvalidTerrain as exc:  # keep the motion: fall back to the ground plane and say why
        terrain = Terrain(name="ground (fit failed)", ground=True, metadata={"fit_error": str(exc)})
    if cfg.pen_sdf == "terrain":
        return terrain, None
    if cfg.pen_sdf == "tsdf_points":
        return terrain, TSDF.from_points(
            points_w,
            normals_w,
            voxel_size=cfg.tsdf_voxel,
            truncation=cfg.tsdf_truncation,
            bounds=bounds,
        )
    return terrain, TSDF.from_mesh(
        terrain, voxel_size=cfg.tsdf_voxel, truncation=cfg.tsdf_truncation, bounds=bounds
    )


def scaled_terrain(terrain, factor: float):
    """``terrain`` scaled by ``factor`` about the world origin (the ground z = 0 stays)."""
    from meshmimic_envs.terrain import Box, Terrain

    boxes = tuple(
        Box(
            center=tuple(factor * np.asarray(b.center)),
            half_extents=tuple(factor * np.asarray(b.half_extents)),
            yaw=b.yaw,
        )
        for b in terrain.boxes
    )
    meshes = []
    for m in terrain.meshes:
        m = m.copy()
        m.apply_scale(factor)
        meshes.append(m)
    return Terrain(
        name=terrain.name,
        boxes=boxes,
        ground=terrain.ground,
        meshes=tuple(meshes),
        metadata={**terrain.metadata, "scaled_by": factor},
    )


def set_contacts(pb: Problem, bundle, valid_idx, clouds, tau, s, cfg) -> int:
    """Pair contact pixels with the nearest body surface points after alignment; returns the pair
    count."""
    h, w = bundle.image_size
    rays = pixel_rays(bundle.intrinsics, h, w)
    frames, bodies, scenes, gaps = [], [], [], []
    focal = float(np.mean(np.diag(bundle.intrinsics)[:2]))
    for i, t in enumerate(valid_idx):
        px = contact_pixels(
            bundle.mask[t],
            bundle.depth[t],
            band_px=cfg.contact_band_px,
            edge_rel=cfg.depth_edge_rel,
            exclusion_px=cfg.edge_exclusion_px,
        )
        if not px.any():
            continue
        c2w = bundle.cam_to_world[t]
        x_cam = rays[px] * bundle.depth[t][px][:, None]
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
    return len(pb.ct_frame)


def set_pen(pb: Problem, bundle, valid_idx, tau, s, cfg) -> int:
    """Body surface points (``pen_points`` per frame) within ``pen_active`` of the surface enter
    L_pen."""
    if pb.sdf is None:
        return 0
    n_surf = bundle.surface_cam.shape[1]
    sel = np.unique(np.linspace(0, n_surf - 1, min(cfg.pen_points, n_surf)).round().astype(int))
    q = bundle.surface_cam[valid_idx][:, sel]
    p = world_of(q, tau, s, bundle.cam_to_world[valid_idx])
    phi = pb.sdf(p.reshape(-1, 3) * (pb.sdf_scale / s))[0].reshape(p.shape[:2]) * (s / pb.sdf_scale)
    near = phi < cfg.pen_active
    pb.pen_frame = _t(np.nonzero(near)[0], torch.long)
    pb.pen_body = _t(q[near])
    return int(near.sum())


def set_feet(pb: Problem, bundle, valid_idx, tau, s, cfg, feet: dict) -> int:
    """Activate foot snapping where a foot's lowest point lies within ``foot_snap_dist`` of the
    surface."""
    if pb.sdf is None:
        return 0
    c2w = bundle.cam_to_world[valid_idx]
    frames, bodies = [], []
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
    if frames:
        pb.ft_frame = _t(np.concatenate(frames), torch.long)
        pb.ft_body = _t(np.concatenate(bodies))
    return len(pb.ft_frame)


def reconstruct(bundle, cfg: ReconstructCfg | None = None, *, mode: Mode = "full"):
    """Reconstruct the metric world motion and the terrain of a :class:`CaptureBundle`.

    Args:
        bundle: the capture (its ``truth``, when present, adds metrics to the report).
        cfg: weights and settings (default :class:`ReconstructCfg`).
        mode: ``"raw"`` (initial scale from depth ratios, no optimisation), ``"align"`` (alignment
            only) or ``"full"`` (alignment then kinematic-consistency optimisation).

    Returns:
        ``(motion, terrain, report)``: world joints of every frame (metres, z up), the fitted
        terrain (metres) and a JSON-able dict (scale, losses before/after, counts, timings, metrics
        when truth is known).

    Raises:
        InvalidCapture: the bundle has too few valid points to reconstruct from.
    """
    cfg = cfg or ReconstructCfg()
    timings, t0 = {}, time.perf_counter()
    valid_idx = np.flatnonzero(bundle.frame_valid)
    pb = build_problem(bundle, valid_idx, cfg)
    surf = bundle.surface_cam[valid_idx]
    facing = facing_mask(surf, bundle.surface_normals_cam[valid_idx], cfg.facing_angle_deg)
    front = facing_mask(surf, bundle.surface_normals_cam[valid_idx], 89.9)
    if bundle.surface_valid is not None:
        facing &= bundle.surface_valid[valid_idx]
        front &= bundle.surface_valid[valid_idx]
    body_cam = [surf[i, facing[i]] for i in range(len(valid_idx))]
    body_vis = [surf[i, front[i]] for i in range(len(valid_idx))]

    h, w = bundle.image_size
    person_depth = [bundle.depth[t][bundle.mask[t] & (bundle.depth[t] > 0)] for t in valid_idx]
    s0 = initial_scale(person_depth, surf, facing)
    clouds = split_clouds(
        bundle,
        valid_idx=valid_idx,
        edge_rel=cfg.depth_edge_rel,
        stride=cfg.cloud_stride,
        voxel_units=cfg.cloud_voxel / s0,
        mask_dilation_px=cfg.mask_dilation_px,
    )
    timings["backproject_s"] = time.perf_counter() - t0

    tau, s = np.zeros((len(valid_idx), 3)), s0
    report: dict = {
        "mode": mode,
        "frames": int(bundle.num_frames),
        "valid_frames": int(len(valid_idx)),
        "image_size": [h, w],
        "scale_init": s0,
    }
    t1 = time.perf_counter()
    if mode != "raw":
        tau, s = align(pb, body_cam, clouds.person_cam, tau, s, cfg, body_visible=body_vis)
    timings["align_s"] = time.perf_counter() - t1
    report["scale_align"] = s

    t2 = time.perf_counter()
    bounds = scene_bounds(
        world_of(bundle.joints_cam[valid_idx], tau, s, bundle.cam_to_world[valid_idx]), cfg
    )
    terrain, tsdf = build_scene(
        s * clouds.background_w, clouds.background_n, bounds, cfg, "reconstruct"
    )
    timings["terrain_s"] = time.perf_counter() - t2
    pb.sdf, pb.sdf_scale = (terrain.sdf if tsdf is None else tsdf.query), s

    t3 = time.perf_counter()
    if mode == "full":
        n_ct = set_contacts(pb, bundle, valid_idx, clouds, tau, s, cfg)
        n_ft = set_feet(pb, bundle, valid_idx, tau, s, cfg, foot_points(bundle))
        set_chamfer(
            pb, chamfer_pairs(tau, s, body_cam, clouds.person_cam, cfg.chamfer_max_dist, body_vis)
        )
        set_pen(pb, bundle, valid_idx, tau, s, cfg)
        report["loss_before"] = evaluate(tau, s, pb, cfg)
        s_align = s
        for k in range(cfg.refine_outer_iters):
            tau, s = minimize(tau, s, pb, cfg, iters=cfg.lbfgs_iters)
            if k + 1 < cfg.refine_outer_iters:
                set_chamfer(
                    pb,
                    chamfer_pairs(
                        tau, s, body_cam, clouds.person_cam, cfg.chamfer_max_dist, body_vis
                    ),
                )
                set_pen(pb, bundle, valid_idx, tau, s, cfg)
        report["loss_after"] = evaluate(tau, s, pb, cfg)
        report.update(contact_pairs=n_ct, foot_snaps=n_ft)
        if abs(s / s_align - 1) > 1e-9:  # the scene follows the refined scale
            terrain = scaled_terrain(terrain, s / s_align)
    timings["refine_s"] = time.perf_counter() - t3
    report["scale"] = s

    joints_w = world_of(bundle.joints_cam[valid_idx], tau, s, bundle.cam_to_world[valid_idx])
    motion = HumanMotion(
        bundle.joint_names,
        _fill_dropped(joints_w, valid_idx, bundle.num_frames),
        bundle.fps,
        dict(bundle.parts),
        source="meshmimic reconstruct",
    )
    timings["total_s"] = time.perf_counter() - t0
    timings["frames_per_s"] = bundle.num_frames / timings["total_s"]
    timings["optimise_frames_per_s"] = bundle.num_frames / max(
        timings["align_s"] + timings["refine_s"], 1e-9
    )
    report["timings"] = timings
    report["background_points"] = int(len(clouds.background_w))
    report["terrain"] = {
        "boxes": len(terrain.boxes),
        "ground": bool(terrain.ground),
        **({"fit_error": terrain.metadata["fit_error"]} if "fit_error" in terrain.metadata else {}),
    }
    if bundle.truth is not None:
        from meshmimic_envs.reconstruct.metrics import reconstruction_metrics

        report["metrics"] = reconstruction_metrics(
            motion,
            terrain,
            bundle.truth.motion(),
            bundle.truth.terrain(),
            segment=cfg.segment_frames,
        )
        report["metrics"]["scale_error"] = s / bundle.truth.scale - 1.0
    return motion, terrain, report


def _fill_dropped(joints_w: np.ndarray, valid_idx: np.ndarray, n: int) -> np.ndarray:
    """``(n, J, 3)``: valid frames as given, dropped frames linearly interpolated (held at the
    ends)."""
    if len(valid_idx) == n:
        return joints_w
    flat = joints_w.reshape(len(valid_idx), -1)
    t = np.arange(n)
    out = np.stack([np.interp(t, valid_idx, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(n, -1, 3)
