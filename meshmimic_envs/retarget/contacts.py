"""Per-frame contact labels of the feet and hands: near the terrain surface and slow.

A point is in contact at frame ``t`` when its height above the terrain, ``sdf(p_t)``, is below a
threshold and its horizontal speed ``||(p_{t+1} - p_{t-1})_xy|| / (2 dt)`` is below
``contact_speed``. Runs of one frame are removed and one-frame gaps filled (binary opening, then
closing, in time). Columns follow :data:`meshmimic_envs.robots.g1.CONTACT_NAMES` (left_foot,
right_foot, left_hand, right_hand).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_closing, binary_opening

from meshmimic_envs.retarget.config import RetargetCfg
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.mapping import FOOT_PARTS, HAND_PARTS, KEYPOINT_PARTS


def horizontal_speed(points: np.ndarray, fps: float) -> np.ndarray:
    """``(T, ...)`` horizontal speed of points (T, ..., 3), m/s (central differences; 0 if T ==
    1)."""
    if len(points) < 2:
        return np.zeros(points.shape[:-1])
    vel = np.gradient(points[..., :2], 1.0 / fps, axis=0)
    return np.linalg.norm(vel, axis=-1)


def clean_labels(labels: np.ndarray) -> np.ndarray:
    """Remove one-frame contacts and fill one-frame gaps, per column of ``labels`` (T, C)."""
    if len(labels) < 3:
        return labels.astype(bool)
    out = np.empty_like(labels, dtype=bool)
    st = np.ones(3, dtype=bool)
    for c in range(labels.shape[1]):
        x = binary_opening(labels[:, c], structure=st)
        out[:, c] = binary_closing(np.pad(x, 1, mode="edge"), structure=st)[1:-1]
    return out


def _height(terrain, points: np.ndarray) -> np.ndarray:
    flat = points.reshape(-1, 3)
    dist, _ = terrain.sdf(flat)
    return np.asarray(dist).reshape(points.shape[:-1])


def human_contact_labels(
    keypoints: np.ndarray,
    fps: float,
    terrain,
    cfg: RetargetCfg,
    *,
    hand_speed: np.ndarray | None = None,
) -> np.ndarray:
    """``(T, 4)`` bool contacts of the (scaled) human keypoints (T, K, 3) on ``terrain``.

    Foot: (toe height < ``foot_contact_height`` and toe slow) or (ankle height <
    ``ankle_contact_height`` and ankle slow). Hand: wrist height < ``hand_contact_height`` and slow,
    the speed taken from ``hand_speed`` ((T, 2) m/s, left and right) when given, else from the
    keypoints. The retargeter passes the unscaled wrist speed times the scale: the scaling centre
    moves from the feet to a supporting hand and back (:func:`mapping.foot_anchor`), which makes a
    planted hand move in the scaled motion (0.2-0.4 m/s in the vaults, where the authored wrist is
    still for 0.25 s).
    """
    cols = []
    for ankle, toe in FOOT_PARTS:
        pa, pt = keypoints[:, KEYPOINT_PARTS.index(ankle)], keypoints[:, KEYPOINT_PARTS.index(toe)]
        toe_c = (_height(terrain, pt) < cfg.foot_contact_height) & (
            horizontal_speed(pt, fps) < cfg.contact_speed
        )
        ank_c = (_height(terrain, pa) < cfg.ankle_contact_height) & (
            horizontal_speed(pa, fps) < cfg.contact_speed
        )
        cols.append(toe_c | ank_c)
    for h, hand in enumerate(HAND_PARTS):
        ph = keypoints[:, KEYPOINT_PARTS.index(hand)]
        speed = horizontal_speed(ph, fps) if hand_speed is None else hand_speed[:, h]
        cols.append((_height(terrain, ph) < cfg.hand_contact_height) & (speed < cfg.contact_speed))
    return clean_labels(np.stack(cols, axis=1))


def end_effector_clearance(
    qpos: np.ndarray, terrain, kin: G1Kinematics | None = None
) -> np.ndarray:
    """``(T, 4)`` lowest ``sdf(p) - r`` over each end effector's collision spheres, m (feet, then
    hands)."""
    kin = kin or G1Kinematics()
    pts = kin.collision_points_trajectory(qpos)  # (T, N, 3)
    clear = _height(terrain, pts) - kin.point_radius[None]
    groups = list(kin.foot_points) + list(kin.hand_points)
    return np.stack([clear[:, g].min(axis=1) for g in groups], axis=1)


def end_effector_positions(qpos: np.ndarray, kin: G1Kinematics | None = None) -> np.ndarray:
    """``(T, 4, 3)`` world positions of the feet's and hands' body origins (ankle roll, wrist yaw),
    m."""
    kin = kin or G1Kinematics()
    bodies = list(kin.foot_bodies) + list(kin.hand_bodies)
    out = np.empty((len(qpos), len(bodies), 3))
    import mujoco

    for t, q in enumerate(qpos):
        kin.data.qpos[:] = q
        mujoco.mj_kinematics(kin.model, kin.data)
        out[t] = kin.data.xpos[bodies]
    return out


def robot_contact_labels(
    qpos: np.ndarray, fps: float, terrain, cfg: RetargetCfg, kin: G1Kinematics | None = None
) -> np.ndarray:
    """``(T, 4)`` bool contacts of the G1 along ``qpos`` (T, 36): end-effector collision surface
    within ``robot_foot_contact_height`` (feet) or ``robot_hand_contact_height`` (hands) of the
    terrain, and slow."""
    kin = kin or G1Kinematics()
    clear = end_effector_clearance(qpos, terrain, kin)
    speed = horizontal_speed(end_effector_positions(qpos, kin), fps)
    thresh = np.array([cfg.robot_foot_contact_height] * 2 + [cfg.robot_hand_contact_height] * 2)
    return clean_labels((clear < thresh) & (speed < cfg.contact_speed))
