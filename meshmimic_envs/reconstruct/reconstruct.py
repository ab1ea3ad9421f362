"""``reconstruct(bundle, cfg) -> (HumanMotion, Terrain, report)``: metric, world-aligned human and
scene.

Stages (MeshMimic, Sec. 3.1-3.2):

1. back-project the depth maps; split person and background points by the mask (edge pixels
   dropped);
2. joint human-scene alignment (:mod:`~meshmimic_envs.reconstruct.align`): per-frame body
   translation and one global scene scale from 2D reprojection + symmetric Chamfer (initial pose:
   :mod:`~meshmimic_envs.reconstruct.initial`);
3. the terrain from the metric background cloud
   (:mod:`~meshmimic_envs.reconstruct.terrain_stage`): planar primitives
   (:func:`terrain.fit_terrain`), completed (:mod:`~meshmimic_envs.reconstruct.scene`), and a TSDF
   (:class:`terrain.TSDF`);
4. kinematic-consistency optimisation over translations and scale:
   ``L = l_a L_align + l_c L_contact + l_p L_pen + l_s L_smooth + l_f L_foot``
   (:mod:`~meshmimic_envs.reconstruct.losses`), its data and activations
   (:mod:`~meshmimic_envs.reconstruct.problem`): contact pixels from the depth-edge band
   (:mod:`~meshmimic_envs.reconstruct.contact`), foot snapping only for feet already near the
   surface;
5. world joints of every frame (dropped frames linearly interpolated in time).
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np

from meshmimic_envs.human.motion import HumanMotion
from meshmimic_envs.reconstruct.align import (
    align,
    chamfer_pairs,
    facing_mask,
    initial_scale,
    set_chamfer,
    visible_points,
)
from meshmimic_envs.reconstruct.backproject import background_cloud, person_clouds
from meshmimic_envs.reconstruct.config import ReconstructCfg
from meshmimic_envs.reconstruct.initial import initial_pose
from meshmimic_envs.reconstruct.losses import GridSdf
from meshmimic_envs.reconstruct.optimize import evaluate, minimize

# re-exported: these lived here before the split (tests and benchmarks import them from here)
from meshmimic_envs.reconstruct.problem import (  # noqa: F401
    FOOT_PARTS,
    build_problem,
    foot_points,
    set_contacts,
    set_feet,
    set_pen,
    support_points,
    world_of,
)
from meshmimic_envs.reconstruct.terrain_stage import (  # noqa: F401
    body_bounds,
    build_scene,
    scene_bounds,
    terrain_tsdf,
)

Mode = Literal["raw", "align", "full"]


def reconstruct(
    bundle,
    cfg: ReconstructCfg | None = None,
    *,
    mode: Mode = "full",
    progress: bool = False,
    trace: dict | None = None,
):
    """Reconstruct the metric world motion and the terrain of a :class:`CaptureBundle`.

    Args:
        bundle: the capture (its ``truth``, when present, adds metrics to the report).
        cfg: weights and settings (default :class:`ReconstructCfg`).
        mode: ``"raw"`` (initial scale from depth ratios, no optimisation), ``"align"`` (alignment
            only) or ``"full"`` (alignment then kinematic-consistency optimisation).
        progress: show a tqdm bar over the stages (back-projection, alignment, terrain, each
            refinement round).
        trace: a dict that receives, per stage (``"init"``, ``"align"``, ``"refine"`` (before
            the contact-consistent pass), ``"full"``), the unknowns ``(tau (V, 3) m, s)`` it
            ended with, and ``"valid_idx"`` (for diagnostics:
            the report stays small).

    Returns:
        ``(motion, terrain, report)``: world joints of every frame (metres, z up), the fitted
        terrain (metres) and a JSON-able dict (scale, losses before/after, counts, timings, metrics
        when truth is known).

    Raises:
        InvalidCapture: the bundle has too few valid points to reconstruct from.
    """
    cfg = cfg or ReconstructCfg()
    from tqdm import tqdm

    rounds = cfg.refine_outer_iters + (cfg.contact_pass_iters > 0) if mode == "full" else 0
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
    h, w = bundle.image_size
    if cfg.visibility:  # hidden behind another limb: no pixel of its own
        for i in range(len(valid_idx)):
            front[i] = visible_points(surf[i], front[i], bundle.intrinsics, (h, w))
            facing[i] &= front[i]
    person_depth = [bundle.depth[t][bundle.mask[t] & (bundle.depth[t] > 0)] for t in valid_idx]
    s_median = initial_scale(person_depth, surf, facing)
    if cfg.init_pose == "keypoints":
        tau0, s0, init_info = initial_pose(
            bundle, valid_idx, pb, surf, facing, s_median, cfg.depth_edge_rel
        )
    else:
        tau0, s0, init_info = np.zeros((len(valid_idx), 3)), s_median, None
    if cfg.visibility:  # hidden behind the scene or an occluder at the initial pose: no pixel
        for i, t in enumerate(valid_idx):
            facing[i] = visible_points(
                surf[i] + tau0[i],
                facing[i],
                bundle.intrinsics,
                (h, w),
                depth=bundle.depth[t],
                mask=bundle.mask[t],
                scale=s0,
            )
    body_cam = [surf[i, facing[i]] for i in range(len(valid_idx))]
    body_vis = [surf[i, front[i]] for i in range(len(valid_idx))]
    person_cam = person_clouds(
        bundle, valid_idx=valid_idx, edge_rel=cfg.depth_edge_rel, max_points=cfg.chamfer_points
    )
    body_cam = [_every_kth(b, cfg.chamfer_points) for b in body_cam]
    timings["backproject_s"] = time.perf_counter() - t0
    stage_done("back-projected")

    tau, s = tau0, s0
    if trace is not None:
        trace.update(valid_idx=valid_idx, init=(tau.copy(), s))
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
    if trace is not None:
        trace["align"] = (tau.copy(), s)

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
    support = None
    if cfg.complete_support and cfg.complete_scene:
        support = support_points(bundle, valid_idx, tau, s, foot_points(bundle), cfg.support_speed)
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
        support=support,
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
        if trace is not None:
            trace["refine"] = (tau.copy(), s)
        if cfg.contact_pass_iters > 0:
            t4 = time.perf_counter()
            tau = contact_pass(pb, bundle, valid_idx, tau, s, cfg, terrain, tsdf, sdf_bounds)
            timings["contact_s"] = time.perf_counter() - t4
            stage_done("contact-consistent pass")
        report["loss_after"] = evaluate(tau, s, pb, cfg)
        report.update(contact_pairs=n_ct, foot_snaps=n_ft)
        if abs(s / s_align - 1) > 1e-9:  # the scene follows the refined scale
            terrain = terrain.scaled(s / s_align)
    timings["refine_s"] = time.perf_counter() - t3
    bar.close()
    report["scale"] = s
    if trace is not None and mode == "full":
        trace["full"] = (tau.copy(), s)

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


def contact_pass(pb, bundle, valid_idx, tau, s, cfg, terrain, tsdf, sdf_bounds) -> np.ndarray:
    """The contact-consistent pass: the refinement's energy once more, with the scale held and
    L_pen and L_foot on the SDF of the whole output ``terrain`` (built at the scale
    ``pb.sdf_scale``), so that the body does not pass through the terrain it comes with; returns
    the translations (V, 3).

    The refinement keeps the solids the wall and support steps inferred out of its SDF (their
    depth is a guess, and with the scale free a foot pushed out of a guessed box drifted the
    scale, t08); here the scale is fixed, so a guessed top or wall only moves the frames that
    touch it. (Skipping it where the completion guessed nothing saved 6 of 30 tuning cases' pass
    and cost W-MPJPE and penetration: it also re-snaps the feet at the refined pose.)"""
    if tsdf is not None and cfg.pen_sdf == "tsdf":
        grid = (
            sdf_bounds
            if sdf_bounds is not None
            else np.stack(
                [tsdf.origin, tsdf.origin + tsdf.voxel_size * (np.array(tsdf.shape) - 1.0)]
            )
        )
        full = terrain_tsdf(terrain, grid, cfg.tsdf_voxel, cfg.tsdf_truncation)
        pb.sdf, pb.sdf_grid = full.query, GridSdf(full)
    else:
        pb.sdf, pb.sdf_grid = terrain.sdf, None
    set_feet(pb, bundle, valid_idx, tau, s, cfg, foot_points(bundle))
    set_pen(pb, bundle, valid_idx, tau, s, cfg, deepest=cfg.contact_conflict)
    tau, _ = minimize(tau, s, pb, cfg, iters=cfg.contact_pass_iters, optimise_scale=False)
    return tau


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
