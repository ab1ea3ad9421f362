"""Synthetic monocular captures made from real mocap and its terrain, with known ground truth.

A virtual hand-held camera follows the person (a smoothed look-at of the pelvis from a slowly
orbiting position, plus shake); MuJoCo's offscreen renderer draws the terrain and the body proxy
(:mod:`meshmimic_envs.human.surface` capsules per bone) into depth and segmentation images
(``MUJOCO_GL=egl``; pixels at the far plane get depth 0). The perception models' errors are then
simulated:

* one unknown global depth scale ``k`` (0.6 to 1.6): depth maps and camera translations are in units
  of ``1/k`` metres (``truth.scale = 1/k`` metres per unit);
* depth noise (multiplicative Gaussian) and flying pixels at depth edges (a mix of the near and far
  depth);
* keypoint noise (Gaussian pixels), outliers with low confidence, scene-occluded keypoints at
  confidence 0;
* occluded frames (a vertical band hides the person: mask, depth and keypoints there are lost) and
  dropped frames (``frame_valid`` False);
* a per-frame error of the body's distance along the pelvis viewing ray (AR(1) noise, metres),
  applied to ``joints_cam`` and ``surface_cam``;
* camera-pose jitter (small rotation and translation noise on ``cam_to_world``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter

from meshmimic_envs.assets import climb_box_files
from meshmimic_envs.capture.bundle import CaptureBundle
from meshmimic_envs.capture.proxy import body_capsules, body_surface, outer_surface_mask
from meshmimic_envs.capture.render import (  # noqa: F401 (re-exported: they lived here)
    CameraCfg,
    DepthRenderer,
    _rotvec_matrix,
    camera_intrinsics,
    camera_path,
    look_at,
)
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human import load_climb
from meshmimic_envs.human.motion import BODY_PARTS

NoiseLevel = Literal["none", "low", "medium", "high"]


@dataclass(kw_only=True)
class CorruptionCfg:
    """Perception errors of a synthetic capture."""

    depth_noise: float = 0.0
    """Standard deviation of the multiplicative depth noise, fraction of the depth."""
    flying_pixel_prob: float = 0.0
    """Probability that a depth-edge pixel becomes a flying pixel (random mix of near and far
    depth)."""
    keypoint_noise_px: float = 0.0
    """Standard deviation of the 2D keypoint noise, pixels."""
    keypoint_outlier_prob: float = 0.0
    """Probability that a keypoint is an outlier (20-40 px off, confidence 0.3-0.6)."""
    occlusion_prob: float = 0.0
    """Probability per frame that an occlusion run of 3-8 frames starts."""
    drop_prob: float = 0.0
    """Probability per frame that the frame is dropped."""
    ray_error: float = 0.0
    """Standard deviation of the body's error along the viewing ray, m (AR(1), correlation 0.5)."""
    cam_rot_jitter_deg: float = 0.0
    """Standard deviation of the camera rotation jitter, degrees per axis."""
    cam_pos_jitter: float = 0.0
    """Standard deviation of the camera position jitter, m per axis."""


NOISE_LEVELS: dict[str, CorruptionCfg] = {
    "none": CorruptionCfg(),
    "low": CorruptionCfg(
        depth_noise=0.005,
        flying_pixel_prob=0.05,
        keypoint_noise_px=1.0,
        keypoint_outlier_prob=0.01,
        occlusion_prob=0.01,
        drop_prob=0.01,
        ray_error=0.05,
        cam_rot_jitter_deg=0.1,
        cam_pos_jitter=0.005,
    ),
    "medium": CorruptionCfg(
        depth_noise=0.01,
        flying_pixel_prob=0.15,
        keypoint_noise_px=2.0,
        keypoint_outlier_prob=0.02,
        occlusion_prob=0.02,
        drop_prob=0.02,
        ray_error=0.1,
        cam_rot_jitter_deg=0.3,
        cam_pos_jitter=0.01,
    ),
    "high": CorruptionCfg(
        depth_noise=0.02,
        flying_pixel_prob=0.3,
        keypoint_noise_px=4.0,
        keypoint_outlier_prob=0.05,
        occlusion_prob=0.04,
        drop_prob=0.05,
        ray_error=0.2,
        cam_rot_jitter_deg=0.6,
        cam_pos_jitter=0.02,
    ),
}
"""Corruption presets of ``meshmimic capture synth --noise``."""


def _keypoint_joints(motion) -> tuple[str, ...]:
    return tuple(motion.parts[p] for p in BODY_PARTS if p in motion.parts)


def synthesize_capture(
    motion,
    terrain,
    *,
    noise: NoiseLevel | CorruptionCfg = "medium",
    scale: float | None = None,
    seed: int = 0,
    cam: CameraCfg | None = None,
    rgb: bool = False,
    points_per_bone: int = 160,
) -> tuple[CaptureBundle, dict]:
    """Render and corrupt a monocular capture of ``motion`` (world metres) on ``terrain``.

    Args:
        motion: the true :class:`HumanMotion` (its frame rate is the video's).
        terrain: the true :class:`Terrain` (rendered with its ground plane).
        noise: a preset of :data:`NOISE_LEVELS` or a :class:`CorruptionCfg`.
        scale: the unknown depth scale ``k`` (scene units per metre); None draws it from U(0.6,
            1.6).
        seed: seeds the camera path and every corruption.
        cam: camera settings (default :class:`CameraCfg`).
        rgb: also render colour images (slower).
        points_per_bone: body surface points per proxy capsule in ``surface_cam``.

    Returns:
        ``(bundle, truth)`` where ``truth`` holds ``scale`` (metres per unit, ``1/k``),
        ``cam_to_world`` (true poses, metres) and ``ray_error (T,)`` metres, for :func:`save_truth`.
    """
    if isinstance(noise, str):
        if noise not in NOISE_LEVELS:
            from meshmimic_envs.errors import NameNotFound

            raise NameNotFound("noise level", noise, NOISE_LEVELS)
        corr = NOISE_LEVELS[noise]
    else:
        corr = noise
    cam = cam or CameraCfg()
    rng = np.random.default_rng(seed)
    k = float(rng.uniform(0.6, 1.6)) if scale is None else float(scale)
    if not (np.isfinite(k) and k > 0):
        raise InvalidConfig(f"scale must be > 0, got {scale}")
    n = motion.num_frames
    kmat = camera_intrinsics(cam)
    pelvis = motion.part("pelvis") if "pelvis" in motion.parts else motion.positions.mean(axis=1)
    pose = camera_path(pelvis, motion.fps, cam, terrain, rng)
    ends, radius, _ = body_capsules(motion)
    surf_w, surf_n_w, surf_part, surf_part_names = body_surface(
        motion, points_per_bone=points_per_bone
    )
    surf_outer = outer_surface_mask(motion, surf_w, surf_part)
    renderer = DepthRenderer(terrain, radius, cam)
    h, w = cam.height, cam.width
    depth = np.zeros((n, h, w), np.float32)
    mask = np.zeros((n, h, w), bool)
    images = np.zeros((n, h, w, 3), np.uint8) if rgb else None
    try:
        for i in range(n):
            depth[i], mask[i] = renderer.render(ends[i], pose[i])
            if rgb:
                renderer.renderer.update_scene(renderer.data, camera="cam")
                images[i] = renderer.renderer.render()
    finally:
        renderer.close()

    rot, pos = pose[:, :3, :3], pose[:, :3, 3]

    def to_cam(p):  # (T, N, 3) world -> camera
        return np.einsum("tji,tnj->tni", rot, p - pos[:, None])

    kp_names = _keypoint_joints(motion)
    kp_idx = [motion.joint_names.index(nm) for nm in kp_names]
    joints_cam = to_cam(motion.positions)
    surf_cam = to_cam(surf_w)
    surf_n_cam = np.einsum("tji,tnj->tni", rot, surf_n_w)

    # 2D keypoints of the true body, visibility against the rendered scene
    kp_cam = joints_cam[:, kp_idx]
    uvw = kp_cam @ kmat.T
    kp = uvw[..., :2] / uvw[..., 2:3]
    conf = np.full(kp.shape[:2], 1.0)
    ui, vi = np.round(kp[..., 0]).astype(int), np.round(kp[..., 1]).astype(int)
    inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h) & (kp_cam[..., 2] > 0.05)
    tt = np.repeat(np.arange(n)[:, None], len(kp_idx), 1)
    d_at = np.where(inside, depth[tt, vi.clip(0, h - 1), ui.clip(0, w - 1)], 0)
    m_at = np.where(inside, mask[tt, vi.clip(0, h - 1), ui.clip(0, w - 1)], False)
    scene_occluded = (~m_at) & (d_at > 0) & (d_at < kp_cam[..., 2] - 0.15)
    conf[~inside | scene_occluded] = 0.0
    conf[conf > 0] = rng.uniform(0.8, 1.0, size=int((conf > 0).sum()))
    kp = kp + corr.keypoint_noise_px * rng.normal(size=kp.shape)
    outlier = (rng.random(conf.shape) < corr.keypoint_outlier_prob) & (conf > 0)
    off = rng.uniform(20, 40, outlier.sum())[:, None] * _unit2(rng, outlier.sum())
    kp[outlier] += off
    conf[outlier] = rng.uniform(0.3, 0.6, outlier.sum())

    # depth corruptions (metric, before the unknown scale)
    valid_px = depth > 0
    if corr.flying_pixel_prob > 0:
        near = minimum_filter(np.where(valid_px, depth, np.inf), size=(1, 3, 3))
        far = maximum_filter(depth, size=(1, 3, 3))
        edge = valid_px & np.isfinite(near) & (far - near > 0.1 * np.maximum(near, 1e-3))
        fly = edge & (rng.random(depth.shape) < corr.flying_pixel_prob)
        mix = rng.uniform(0.2, 0.8, fly.sum())
        depth[fly] = (mix * near[fly] + (1 - mix) * far[fly]).astype(np.float32)
    if corr.depth_noise > 0:
        depth *= (1 + corr.depth_noise * rng.normal(size=depth.shape)).astype(np.float32)
        depth[~valid_px] = 0.0

    # occlusion runs: a vertical band over the person hides mask, depth and keypoints
    occluded = np.zeros(n, bool)
    i = 0
    while i < n:
        if rng.random() < corr.occlusion_prob:
            run = int(rng.integers(3, 9))
            cols = np.flatnonzero(mask[i].any(axis=0))
            centre = int(rng.choice(cols)) if len(cols) else w // 2
            half = max(2, w // 12)
            lo, hi = max(0, centre - half), min(w, centre + half)
            sl = slice(i, min(n, i + run))
            mask[sl, :, lo:hi] = False
            depth[sl, :, lo:hi] = 0.0
            band = (kp[sl, :, 0] >= lo) & (kp[sl, :, 0] < hi)
            conf[sl][band] = 0.0
            occluded[sl] = True
            i += run
        else:
            i += 1

    # errors of the body model: distance along the pelvis ray
    e = np.zeros(n)
    if corr.ray_error > 0:
        white = rng.normal(size=n) * corr.ray_error * np.sqrt(1 - 0.25)
        e[0] = rng.normal() * corr.ray_error
        for i in range(1, n):
            e[i] = 0.5 * e[i - 1] + white[i]
    pel_cam = to_cam(pelvis[:, None])[:, 0]
    ray = pel_cam / np.linalg.norm(pel_cam, axis=1, keepdims=True)
    joints_obs = joints_cam + e[:, None, None] * ray[:, None]
    surf_obs = surf_cam + e[:, None, None] * ray[:, None]

    # camera-pose jitter, then the unknown scale on depth and camera translations
    given = pose.copy()
    given[:, :3, :3] = rot @ _rotvec_matrix(
        np.radians(corr.cam_rot_jitter_deg) * rng.normal(size=(n, 3))
    )
    given[:, :3, 3] = pos + corr.cam_pos_jitter * rng.normal(size=(n, 3))
    given[:, :3, 3] *= k
    depth *= k

    valid = rng.random(n) >= corr.drop_prob
    valid[rng.integers(n)] = True
    for arr in (depth, mask, kp, conf, joints_obs, surf_obs):
        arr[~valid] = 0
    surf_n_cam = surf_n_cam.copy()
    surf_n_cam[~valid] = [0.0, 0.0, 1.0]
    given[~valid] = np.eye(4)
    meta = {
        "producer": "meshmimic_envs.capture.synthetic",
        "source": motion.source,
        "seed": seed,
        "noise": noise if isinstance(noise, str) else "custom",
        "corruption": vars(corr).copy(),
        "camera": vars(cam).copy(),
        "occluded_frames": int(occluded.sum()),
        "dropped_frames": int((~valid).sum()),
    }
    bundle = CaptureBundle(
        fps=motion.fps,
        intrinsics=kmat,
        depth=depth,
        mask=mask,
        cam_to_world=given,
        keypoints_2d=kp,
        keypoint_conf=conf,
        joints_cam=joints_obs,
        surface_cam=surf_obs,
        surface_normals_cam=surf_n_cam,
        frame_valid=valid,
        joint_names=motion.joint_names,
        keypoint_joints=kp_names,
        parts=dict(motion.parts),
        surface_part=surf_part,
        surface_valid=surf_outer,
        surface_part_names=surf_part_names,
        rgb=images,
        metadata=meta,
    )
    return bundle, {"scale": 1.0 / k, "cam_to_world": pose, "ray_error": e}


def _unit2(rng: np.random.Generator, n: int) -> np.ndarray:
    ang = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


def climb_capture(
    index: int,
    *,
    frames: tuple[int, int] | None = None,
    fps: float = 30.0,
    noise: NoiseLevel | CorruptionCfg = "medium",
    scale: float | None = None,
    seed: int = 0,
    cam: CameraCfg | None = None,
    rgb: bool = False,
    points_per_bone: int = 160,
    person_scale: float = 1.0,
):
    """Synthetic capture of climbing sequence ``index`` (frames ``A:B`` of the 120 Hz mocap,
    resampled).

    ``person_scale`` scales the person and the boxes together about the world origin (a smaller or
    taller subject on proportionally sized boxes, as holosoma scales its problems; the ground stays
    at z = 0); the camera keeps its metric distance and height.

    Returns ``(bundle, truth_motion, truth_terrain, truth)`` (see :func:`synthesize_capture`).
    """
    from meshmimic_envs.terrain import Terrain

    motion = load_climb(index)
    if frames is not None:
        motion = motion.slice(frames[0], frames[1])
    if fps != motion.fps:
        motion = motion.resample(fps)
    terrain = Terrain.from_mesh_files(climb_box_files(index), name=f"climb/{index}")
    if not (np.isfinite(person_scale) and person_scale > 0):
        raise InvalidConfig(f"person_scale must be > 0, got {person_scale}")
    if person_scale != 1.0:
        motion = motion.transformed(scale=person_scale)
        terrain = terrain.scaled(person_scale, metadata_key="person_scale")
    bundle, truth = synthesize_capture(
        motion,
        terrain,
        noise=noise,
        scale=scale,
        seed=seed,
        cam=cam,
        rgb=rgb,
        points_per_bone=points_per_bone,
    )
    return bundle, motion, terrain, truth
