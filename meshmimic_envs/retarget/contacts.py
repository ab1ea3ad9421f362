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


MAX_SOLE_OFFSET = 0.15
"""An estimated sole offset is clipped to this, m (beyond it the terrain, not the markers, is
off)."""
MIN_REST_SECONDS = 0.25
"""A surface needs this much slow toe time for its own sole offset estimate, s."""


def surface_ids(terrain, points: np.ndarray) -> np.ndarray:
    """``(N,)`` index of the terrain surface nearest each point (N, 3): 0 the ground, then one per
    box, then one per mesh solid (-1 when the terrain has none)."""
    from meshmimic_envs.terrain.sdf import box_sdf, ground_sdf, mesh_sdf

    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    parts = [ground_sdf(pts)[0] if terrain.ground else np.full(len(pts), np.inf)]
    parts += [box_sdf(pts, b)[0] for b in terrain.boxes]
    parts += [mesh_sdf(pts, m)[0] for m in getattr(terrain, "_mesh_solids", ())]
    dist = np.stack(parts, axis=1)
    ids = np.argmin(dist, axis=1)
    ids[~np.isfinite(dist.min(axis=1))] = -1
    return ids


def estimate_sole_offset(
    keypoints: np.ndarray, fps: float, terrain, cfg: RetargetCfg
) -> tuple[np.ndarray, dict]:
    """Marker-to-sole offset of the human's feet, per frame and foot ``(T, 2)`` m, and a report.

    Motion capture puts the foot joints (ankle, toe base) some centimetres above the sole, by an
    amount that depends on the skeleton, the marker set and how the capture's floor was registered
    to the terrain (the climbing sequences' toe joints rest 1-3 cm above the box tops but 6-8 cm
    above the floor in sequences 2-4). For each terrain surface (the ground, each box, each mesh
    solid) the toe's rest height is the 10th percentile of its height above that surface over the
    frames where it is slow (< ``contact_speed``) and nearest that surface; the surface's offset is
    ``clip(rest - cfg.rest_toe_height, 0, MAX_SOLE_OFFSET)``. A surface with less than
    ``MIN_REST_SECONDS`` of slow toe frames gets 0. ``cfg.sole_offset`` set: that value everywhere.
    """
    toe_idx = [KEYPOINT_PARTS.index(toe) for _, toe in FOOT_PARTS]
    toes = keypoints[:, toe_idx]  # (T, 2, 3)
    num = len(keypoints)
    if cfg.sole_offset is not None:
        return np.full((num, 2), float(cfg.sole_offset)), {"sole_offset_m": cfg.sole_offset}
    ids = surface_ids(terrain, toes).reshape(num, 2)
    height = _height(terrain, toes)  # (T, 2)
    slow = horizontal_speed(toes, fps) < cfg.contact_speed
    offsets = np.zeros((num, 2))
    per_surface = {}
    for sid in np.unique(ids[ids >= 0]):
        on = (ids == sid) & slow & (height > -0.02)
        if on.sum() < MIN_REST_SECONDS * fps:
            continue
        rest = float(np.percentile(height[on], 10))
        off = float(np.clip(rest - cfg.rest_toe_height, 0.0, MAX_SOLE_OFFSET))
        offsets[ids == sid] = off
        per_surface[_surface_name(terrain, int(sid))] = {
            "toe_rest_height_m": round(rest, 4),
            "sole_offset_m": round(off, 4),
        }
    return offsets, {"per_surface": per_surface}


def _surface_name(terrain, sid: int) -> str:
    if sid == 0:
        return "ground"
    if sid <= len(terrain.boxes):
        return f"box_{sid - 1}"
    return f"mesh_{sid - 1 - len(terrain.boxes)}"


def human_contact_labels(
    keypoints: np.ndarray,
    fps: float,
    terrain,
    cfg: RetargetCfg,
    *,
    hand_speed: np.ndarray | None = None,
    sole_offset: np.ndarray | None = None,
) -> np.ndarray:
    """``(T, 4)`` bool contacts of the (scaled) human keypoints (T, K, 3) on ``terrain``.

    Foot: (toe height < ``foot_contact_height`` and toe slow) or (ankle height <
    ``ankle_contact_height`` and ankle slow), heights less ``sole_offset`` ((T, 2) m per frame
    and foot, :func:`estimate_sole_offset`; default 0). Hand: wrist height <
    ``hand_contact_height`` and slow, the speed taken from ``hand_speed`` ((T, 2) m/s, left and
    right) when given, else from the keypoints. The retargeter passes the unscaled wrist speed
    times the scale: the scaling centre moves from the feet to a supporting hand and back
    (:func:`mapping.foot_anchor`), which makes a planted hand move in the scaled motion (0.2-0.4
    m/s in the vaults, where the authored wrist is still for 0.25 s).
    """
    cols = []
    off = np.zeros((len(keypoints), 2)) if sole_offset is None else np.asarray(sole_offset)
    for e, (ankle, toe) in enumerate(FOOT_PARTS):
        pa, pt = keypoints[:, KEYPOINT_PARTS.index(ankle)], keypoints[:, KEYPOINT_PARTS.index(toe)]
        toe_c = (_height(terrain, pt) - off[:, e] < cfg.foot_contact_height) & (
            horizontal_speed(pt, fps) < cfg.contact_speed
        )
        ank_c = (_height(terrain, pa) - off[:, e] < cfg.ankle_contact_height) & (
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
