"""The initial pose of the alignment from the keypoints and the visible body points' depth
(``ReconstructCfg(init_pose="keypoints")``)."""

from __future__ import annotations

import numpy as np

from meshmimic_envs.reconstruct.align import depth_ratio_scale, keypoint_translations
from meshmimic_envs.reconstruct.backproject import depth_edges, mask_box
from meshmimic_envs.reconstruct.losses import Problem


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


def initial_pose(
    bundle,
    valid_idx,
    pb: Problem,
    surf,
    facing,
    s_fallback: float,
    edge_rel: float,
    min_keypoints: int = 6,
):
    """Initial ``(tau (V, 3) m, s, info)`` of the alignment.

    1. ``tau_t`` from the keypoints alone (:func:`align.keypoint_translations`) in the frames with
       at least ``min_keypoints`` confident keypoints: the body's known size in pixels fixes its
       distance, whatever the depth scale and the error along the ray (with 3 keypoints, in a frame
       an occluder hides, it was off by up to 1.4 m).
    2. ``s`` = median over those frames of the per-frame medians of ``z / d`` over the facing body
       points that land on person pixels (:func:`align.depth_ratio_scale`); the median of the
       medians of all facing points and all person pixels (``s_fallback``, the estimate before)
       was biased by up to 12 % when a box hid part of the body or the ray error was large.
    3. each of those ``tau_t`` moves along the body's viewing ray so that its visible points lie
       at the depth ``s d`` of their pixels (the alignment's Chamfer pairs reach 30 cm; at high
       noise the error along the ray alone reaches 40 cm).
    4. the other frames take the body centre's world position interpolated in time between those
       frames (held at the ends): the scene is static and the person moves smoothly, while their
       own evidence (a few keypoints, a sliver of mask) fixes nothing.
    """
    kp_conf = pb.kp_conf.numpy()
    kp_tau, ok = keypoint_translations(
        pb.kp_cam.numpy(), pb.kp_2d.numpy(), kp_conf, bundle.intrinsics
    )
    ok &= (kp_conf > 0).sum(1) >= min(min_keypoints, kp_conf.shape[1])
    info = {"scale_median_ratio": float(s_fallback), "keypoint_frames": int(ok.sum())}
    if ok.sum() < max(3, len(valid_idx) // 10):
        info["fallback"] = "too few frames with keypoints: depth-ratio scale, tau 0"
        return np.zeros((len(valid_idx), 3)), float(s_fallback), info
    good = np.flatnonzero(ok)
    facing_pts = [surf[i, facing[i]] for i in good]
    depth = [bundle.depth[valid_idx[i]] for i in good]
    mask = [
        _clean_person_mask(bundle.mask[valid_idx[i]], d, edge_rel)
        for i, d in zip(good, depth, strict=True)
    ]
    s_t, _ = depth_ratio_scale(facing_pts, kp_tau[good], depth, mask, bundle.intrinsics)
    fine = np.isfinite(s_t)
    if fine.sum() < 3:
        info["fallback"] = "too few frames with visible body points: depth-ratio scale"
        s0 = float(s_fallback)
    else:
        s0 = float(np.median(s_t[fine]))
        info.update(
            scale_keypoints=s0,
            scale_frame_spread=float(np.subtract(*np.percentile(s_t[fine], [75, 25])) / s0),
        )
    # 3. along the ray: the depth offset of the visible points to their pixels
    tau = kp_tau.copy()
    for k in np.flatnonzero(fine):
        i = good[k]
        p = facing_pts[k] + tau[i]
        uvw = p @ bundle.intrinsics.T
        u = np.round(uvw[:, 0] / uvw[:, 2]).astype(int)
        v = np.round(uvw[:, 1] / uvw[:, 2]).astype(int)
        hh, ww = mask[k].shape
        inside = (u >= 0) & (u < ww) & (v >= 0) & (v < hh) & (p[:, 2] > 0.1)
        u, v, p = u[inside], v[inside], p[inside]
        hit = mask[k][v, u] & (depth[k][v, u] > 0)
        if hit.sum() < 10:
            continue
        dz = float(np.median(s0 * depth[k][v[hit], u[hit]] - p[hit, 2]))
        centre = p[hit].mean(0)
        tau[i] += dz * centre / centre[2]
    # 4. the other frames: the body centre's world position interpolated in time
    if len(good) < len(valid_idx):
        rot, pos = pb.cam_rot.numpy(), s0 * pb.cam_pos.numpy()
        centre = pb.kp_cam.numpy().mean(axis=1)  # (V, 3) m, camera frames
        world = pos + np.einsum("vij,vj->vi", rot, centre + tau)
        t = pb.times.numpy()
        bad = np.flatnonzero(~ok)
        filled = np.stack([np.interp(t[bad], t[good], world[good, d]) for d in range(3)], axis=1)
        tau[bad] = np.einsum("vji,vj->vi", rot[bad], filled - pos[bad]) - centre[bad]
        info["interpolated_frames"] = int(len(bad))
    return tau, s0, info
