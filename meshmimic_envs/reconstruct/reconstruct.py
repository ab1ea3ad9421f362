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
    depth_ratio_scale,
    facing_mask,
    initial_scale,
    keypoint_translations,
    set_chamfer,
)
from meshmimic_envs.reconstruct.backproject import (
    background_cloud,
    depth_edges,
    mask_box,
    person_clouds,
    pixel_rays,
)
from meshmimic_envs.reconstruct.config import ReconstructCfg
from meshmimic_envs.reconstruct.contact import contact_pixels
from meshmimic_envs.reconstruct.losses import GridSdf, Problem
from meshmimic_envs.reconstruct.optimize import evaluate, minimize
from meshmimic_envs.reconstruct.scene import complete_terrain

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
    points_w: np.ndarray,
    normals_w: np.ndarray,
    bounds: np.ndarray,
    cfg: ReconstructCfg,
    name: str,
    *,
    sdf_bounds: np.ndarray | None = None,
    viewpoint: np.ndarray | None = None,
    pixel_angle: float = 0.0,
):
    """Terrain primitives and TSDF of the metric background cloud inside ``bounds`` (2, 3).

    The fit sees at most ``cfg.fit_points`` of the points (an even random subsample: the fit's
    edge estimates read point densities, which such a subsample keeps). The TSDF covers
    ``sdf_bounds`` (default ``bounds``): only the region the body visits is ever queried.
    """
    from meshmimic_envs.terrain import TSDF, Terrain, fit_terrain

    inside = np.all((points_w >= bounds[0]) & (points_w <= bounds[1]), axis=1)
    points_w, normals_w = points_w[inside], normals_w[inside]
    if len(points_w) < 10:
        raise InvalidCapture(
            f"{name}: the background cloud has only {len(points_w)} points near the person"
        )
    fit_p, fit_n = points_w, normals_w
    if cfg.fit_points and len(points_w) > cfg.fit_points:
        pick = np.sort(
            np.random.default_rng(0).choice(len(points_w), cfg.fit_points, replace=False)
        )
        fit_p, fit_n = points_w[pick], normals_w[pick]
    try:
        terrain = fit_terrain(fit_p, fit_n)
        if cfg.complete_scene:
            terrain = complete_terrain(
                terrain,
                fit_p,
                fit_n,
                viewpoint=viewpoint,
                pixel_angle=pixel_angle,
                lost_px=1.0,  # the pixel next to the depth edge
            )
    except InvalidTerrain as exc:  # keep the motion: fall back to the ground plane and say why
        terrain = Terrain(name="ground (fit failed)", ground=True, metadata={"fit_error": str(exc)})
    grid = bounds if sdf_bounds is None else sdf_bounds
    if cfg.pen_sdf == "terrain":
        return terrain, None
    if cfg.pen_sdf == "tsdf_points":
        return terrain, TSDF.from_points(
            points_w,
            normals_w,
            voxel_size=cfg.tsdf_voxel,
            truncation=cfg.tsdf_truncation,
            bounds=grid,
        )
    return terrain, terrain_tsdf(terrain, grid, cfg.tsdf_voxel, cfg.tsdf_truncation)


def terrain_tsdf(terrain, bounds: np.ndarray, voxel: float, truncation: float):
    """The :class:`~meshmimic_envs.terrain.TSDF` of ``terrain``'s exact SDF on the grid of
    ``bounds`` (2, 3), m (the nodes of ``TSDF.from_mesh``).

    Only nodes within ``truncation`` of a solid's bounding box or of the ground get the exact
    (vectorised) SDF; every other node is farther than the truncation from all surfaces, so it
    holds ``+truncation`` without evaluation.
    """
    from meshmimic_envs.terrain import TSDF

    bounds = np.asarray(bounds, float)
    shape = tuple(int(n) for n in np.ceil((bounds[1] - bounds[0]) / voxel).astype(int) + 2)
    axes = [bounds[0, d] + voxel * np.arange(shape[d]) for d in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    near = np.zeros(len(nodes), bool)
    if terrain.ground:
        near |= nodes[:, 2] < truncation
    solids = [b.corners() for b in terrain.boxes] + [np.asarray(m.vertices) for m in terrain.meshes]
    for corners in solids:
        lo, hi = corners.min(axis=0) - truncation, corners.max(axis=0) + truncation
        near |= np.all((nodes >= lo) & (nodes <= hi), axis=1)
    values = np.full(len(nodes), truncation)
    if near.any():
        values[near] = np.clip(terrain.sdf(nodes[near])[0], -truncation, truncation)
    return TSDF(bounds[0].copy(), float(voxel), float(truncation), values.reshape(shape))


def body_bounds(points_w: np.ndarray, margin: float) -> np.ndarray:
    """``(2, 3)`` bounds of world points ``(..., 3)`` grown by ``margin`` m on every side."""
    flat = points_w.reshape(-1, 3)
    return np.stack([flat.min(0) - margin, flat.max(0) + margin])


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
    # a TSDF reads +truncation everywhere farther than it: such points are not near
    near = phi < min(cfg.pen_active, cfg.tsdf_truncation - cfg.tsdf_voxel)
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


def reconstruct(
    bundle, cfg: ReconstructCfg | None = None, *, mode: Mode = "full", progress: bool = False
):
    """Reconstruct the metric world motion and the terrain of a :class:`CaptureBundle`.

    Args:
        bundle: the capture (its ``truth``, when present, adds metrics to the report).
        cfg: weights and settings (default :class:`ReconstructCfg`).
        mode: ``"raw"`` (initial scale from depth ratios, no optimisation), ``"align"`` (alignment
            only) or ``"full"`` (alignment then kinematic-consistency optimisation).
        progress: show a tqdm bar over the stages (back-projection, alignment, terrain, each
            refinement round).

    Returns:
        ``(motion, terrain, report)``: world joints of every frame (metres, z up), the fitted
        terrain (metres) and a JSON-able dict (scale, losses before/after, counts, timings, metrics
        when truth is known).

    Raises:
        InvalidCapture: the bundle has too few valid points to reconstruct from.
    """
    cfg = cfg or ReconstructCfg()
    from tqdm import tqdm

    rounds = cfg.refine_outer_iters if mode == "full" else 0
    bar = tqdm(
        total=3 + rounds, desc="reconstruct", unit="stage", disable=not progress, leave=False
    )

    def stage_done(name: str) -> None:
        bar.set_postfix_str(name, refresh=False)
        bar.update()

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
    s_median = initial_scale(person_depth, surf, facing)
    if cfg.init_pose == "keypoints":
        tau0, s0, init_info = initial_pose(
            bundle, valid_idx, pb, surf, facing, s_median, cfg.depth_edge_rel
        )
    else:
        tau0, s0, init_info = np.zeros((len(valid_idx), 3)), s_median, None
    person_cam = person_clouds(
        bundle, valid_idx=valid_idx, edge_rel=cfg.depth_edge_rel, max_points=cfg.chamfer_points
    )
    body_cam = [_every_kth(b, cfg.chamfer_points) for b in body_cam]
    timings["backproject_s"] = time.perf_counter() - t0
    stage_done("back-projected")

    tau, s = tau0, s0
    report: dict = {
        "mode": mode,
        "frames": int(bundle.num_frames),
        "valid_frames": int(len(valid_idx)),
        "image_size": [h, w],
        "scale_init": s0,
    }
    if init_info is not None:
        report["init"] = init_info
    t1 = time.perf_counter()
    if mode != "raw":
        tau, s = align(pb, body_cam, person_cam, tau, s, cfg, body_visible=body_vis)
    timings["align_s"] = time.perf_counter() - t1
    stage_done("aligned")
    report["scale_align"] = s

    t2 = time.perf_counter()
    c2w_valid = bundle.cam_to_world[valid_idx]
    bounds = scene_bounds(world_of(bundle.joints_cam[valid_idx], tau, s, c2w_valid), cfg)
    bg_w, bg_n = background_cloud(
        bundle,
        frames=valid_idx[:: max(1, cfg.cloud_frame_stride)],
        edge_rel=cfg.depth_edge_rel,
        stride=cfg.cloud_stride,
        voxel_units=cfg.cloud_voxel / s,
        mask_dilation_px=cfg.mask_dilation_px,
        bounds_units=bounds / s,
    )
    timings["background_s"] = time.perf_counter() - t2
    sdf_bounds = None
    if cfg.sdf_margin is not None:
        sdf_bounds = body_bounds(world_of(surf, tau, s, c2w_valid), cfg.sdf_margin + cfg.tsdf_voxel)
    terrain, tsdf = build_scene(
        s * bg_w,
        bg_n,
        bounds,
        cfg,
        "reconstruct",
        sdf_bounds=sdf_bounds,
        viewpoint=s * c2w_valid[:, :3, 3].mean(axis=0),
        pixel_angle=1.0 / float(np.mean(np.diag(bundle.intrinsics)[:2])),
    )
    timings["terrain_s"] = time.perf_counter() - t2
    stage_done("terrain fitted")
    pb.sdf, pb.sdf_scale = (terrain.sdf if tsdf is None else tsdf.query), s
    pb.sdf_grid = None if tsdf is None else GridSdf(tsdf)

    t3 = time.perf_counter()
    if mode == "full":
        n_ct = set_contacts(pb, bundle, valid_idx, tau, s, cfg)
        n_ft = set_feet(pb, bundle, valid_idx, tau, s, cfg, foot_points(bundle))
        set_chamfer(pb, chamfer_pairs(tau, s, body_cam, person_cam, cfg.chamfer_max_dist, body_vis))
        set_pen(pb, bundle, valid_idx, tau, s, cfg)
        report["loss_before"] = evaluate(tau, s, pb, cfg)
        s_align = s
        for k in range(cfg.refine_outer_iters):
            tau, s = minimize(tau, s, pb, cfg, iters=cfg.lbfgs_iters)
            stage_done(f"refined {k + 1}/{cfg.refine_outer_iters}")
            if k + 1 < cfg.refine_outer_iters:
                set_chamfer(
                    pb,
                    chamfer_pairs(tau, s, body_cam, person_cam, cfg.chamfer_max_dist, body_vis),
                )
                set_pen(pb, bundle, valid_idx, tau, s, cfg)
        report["loss_after"] = evaluate(tau, s, pb, cfg)
        report.update(contact_pairs=n_ct, foot_snaps=n_ft)
        if abs(s / s_align - 1) > 1e-9:  # the scene follows the refined scale
            terrain = terrain.scaled(s / s_align)
    timings["refine_s"] = time.perf_counter() - t3
    bar.close()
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
    report["background_points"] = int(len(bg_w))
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


def _clean_person_mask(mask: np.ndarray, depth: np.ndarray, edge_rel: float) -> np.ndarray:
    """The person pixels off the depth edges among them (flying pixels mix the person's depth with
    the background's, up to 30 % of the silhouette at high noise, and bias a depth ratio)."""
    box = mask_box(mask, 2)
    out = np.zeros_like(mask)
    if box is None:
        return out
    m, d = mask[box], depth[box].astype(np.float64)
    out[box] = m & (d > 0) & ~depth_edges(np.where(m, d, 0.0), edge_rel, holes=False)
    return out


def initial_pose(bundle, valid_idx, pb: Problem, surf, facing, s_fallback: float, edge_rel: float):
    """Initial ``(tau (V, 3) m, s, info)`` of the alignment.

    1. ``tau_t`` from the keypoints alone (:func:`align.keypoint_translations`): the body's known
       size in pixels fixes its distance, whatever the depth scale and the error along the ray.
    2. ``s`` = median over frames of the per-frame medians of ``z / d`` over the facing body points
       that land on person pixels (:func:`align.depth_ratio_scale`); the median of the medians of
       all facing points and all person pixels (``s_fallback``, the estimate before) was biased
       by up to 12 % when a box hid part of the body or the ray error was large.
    3. each ``tau_t`` moves along the body's viewing ray so that its visible points lie at the
       depth ``s d`` of their pixels (the alignment's Chamfer pairs reach 30 cm; at high noise
       the error along the ray alone reaches 40 cm). Frames without enough keypoints take the
       translation of the nearest frame that has them.
    """
    kp_tau, ok = keypoint_translations(
        pb.kp_cam.numpy(), pb.kp_2d.numpy(), pb.kp_conf.numpy(), bundle.intrinsics
    )
    info = {"scale_median_ratio": float(s_fallback), "keypoint_frames": int(ok.sum())}
    if ok.sum() < max(3, len(valid_idx) // 10):
        info["fallback"] = "too few frames with keypoints: depth-ratio scale, tau 0"
        return np.zeros((len(valid_idx), 3)), float(s_fallback), info
    good = np.flatnonzero(ok)
    nearest = good[np.abs(np.arange(len(valid_idx))[:, None] - good[None]).argmin(1)]
    kp_tau = kp_tau[nearest]
    facing_pts = [surf[i, facing[i]] for i in range(len(valid_idx))]
    depth = [bundle.depth[t] for t in valid_idx]
    mask = [_clean_person_mask(bundle.mask[t], bundle.depth[t], edge_rel) for t in valid_idx]
    s_t, n_t = depth_ratio_scale(facing_pts, kp_tau, depth, mask, bundle.intrinsics)
    fine = np.isfinite(s_t)
    if fine.sum() < 3:
        info["fallback"] = "too few frames with visible body points: depth-ratio scale"
        return kp_tau, float(s_fallback), info
    s0 = float(np.median(s_t[fine]))
    info.update(
        scale_keypoints=s0,
        scale_frame_spread=float(np.subtract(*np.percentile(s_t[fine], [75, 25])) / s0),
    )
    # 3. along the ray: the depth offset of the visible points to their pixels
    tau = kp_tau.copy()
    for i in np.flatnonzero(fine):
        p = facing_pts[i] + tau[i]
        uvw = p @ bundle.intrinsics.T
        u = np.round(uvw[:, 0] / uvw[:, 2]).astype(int)
        v = np.round(uvw[:, 1] / uvw[:, 2]).astype(int)
        hh, ww = mask[i].shape
        inside = (u >= 0) & (u < ww) & (v >= 0) & (v < hh) & (p[:, 2] > 0.1)
        u, v, p = u[inside], v[inside], p[inside]
        hit = mask[i][v, u] & (depth[i][v, u] > 0)
        if hit.sum() < 10:
            continue
        dz = float(np.median(s0 * depth[i][v[hit], u[hit]] - p[hit, 2]))
        centre = p[hit].mean(0)
        tau[i] += dz * centre / centre[2]
    return tau, s0, info


def _every_kth(points: np.ndarray, most: int | None) -> np.ndarray:
    """Every k-th row of ``points`` so that at most ``most`` remain (all when ``most`` is None)."""
    if most is None or len(points) <= most:
        return points
    return points[:: int(np.ceil(len(points) / most))]


def _fill_dropped(joints_w: np.ndarray, valid_idx: np.ndarray, n: int) -> np.ndarray:
    """``(n, J, 3)``: valid frames as given, dropped frames linearly interpolated (held at the
    ends)."""
    if len(valid_idx) == n:
        return joints_w
    flat = joints_w.reshape(len(valid_idx), -1)
    t = np.arange(n)
    out = np.stack([np.interp(t, valid_idx, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(n, -1, 3)
