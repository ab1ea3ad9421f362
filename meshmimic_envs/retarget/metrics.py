"""Retargeting quality metrics, with OmniRetarget's definitions so figures compare across methods.

All take a G1 ``qpos`` trajectory (T, 36) at ``fps``, the terrain (``sdf(points) -> (dist, grad)``)
and the human's contact labels (T, 4) (:func:`contacts.human_contact_labels`, columns left_foot,
right_foot, left_hand, right_hand), so that any retargeter's output is judged against the same human
contacts.

- penetration: per frame ``depth_t = max(0, -min_i (sdf(p_i) - r_i))`` over the G1 collision
  spheres; reports the max and mean depth (m) and the fraction of frames deeper than 1 cm;
- foot sliding: over steps ``t-1 -> t`` where the human foot is in contact at both frames, the
  robot toe's horizontal speed ``||(p_t - p_{t-1})_xy|| fps``; the fraction of those steps faster
  than 1 cm/s and the mean speed (m/s);
- contact preservation: fraction of the human's (frame, end effector) contacts that the robot
  reproduces: its end effector's collision surface within 2 cm of the terrain (OmniRetarget's test),
  and for a hand also its wrist's horizontal speed below 0.3 m/s (the robot contact labels' speed),
  so that a hand sliding over the surface it should rest on is not counted as kept (feet have
  the sliding metric for that);
- joint-limit violations: fraction of frames with a joint outside its range, and the largest excess
  (rad);
- velocity-limit violations: fraction of frame transitions with ``|dq/dt| > v_max``, and the largest
  ratio;
- seconds per frame of the solve (given by the caller).

A metric with nothing to measure (contact preservation without human contacts, foot sliding without
a foot contact step) is ``None``, and ``not_measured`` names it with the reason: a ratio over no
cases is not a perfect score.
"""

from __future__ import annotations

import numpy as np

from meshmimic_envs.retarget.contacts import (
    end_effector_clearance,
    end_effector_positions,
    horizontal_speed,
)
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.mapping import KEYPOINT_PARTS

PENETRATION_DEPTH = 0.01
"""Frames deeper than this count as penetrating, m."""
SLIDING_SPEED = 0.01
"""A contact foot faster than this slides, m/s."""
CONTACT_DISTANCE = 0.02
"""A human contact is preserved when the robot's end effector is this close to the terrain, m."""
HAND_CONTACT_SPEED = 0.3
"""... and, for a hand, when its wrist's horizontal speed is below this, m/s
(``RetargetCfg.contact_speed``)."""


def penetration_depth(qpos: np.ndarray, terrain, kin: G1Kinematics | None = None) -> np.ndarray:
    """``(T,)`` deepest penetration of any G1 collision sphere per frame, m (0 when clear)."""
    kin = kin or G1Kinematics()
    pts = kin.collision_points_trajectory(qpos)
    dist, _ = terrain.sdf(pts.reshape(-1, 3))
    clear = np.asarray(dist).reshape(pts.shape[:2]) - kin.point_radius[None]
    return np.maximum(0.0, -clear.min(axis=1))


def toe_positions(qpos: np.ndarray, kin: G1Kinematics | None = None) -> np.ndarray:
    """``(T, 2, 3)`` world positions of the left and right toe keypoints, m."""
    kin = kin or G1Kinematics()
    kp = kin.keypoints_trajectory(qpos)
    return kp[:, [KEYPOINT_PARTS.index("left_toe"), KEYPOINT_PARTS.index("right_toe")]]


def retarget_metrics(
    qpos: np.ndarray,
    fps: float,
    terrain,
    human_contacts: np.ndarray,
    *,
    seconds_per_frame: float | None = None,
    kin: G1Kinematics | None = None,
) -> dict:
    """The metrics of the module docstring as a JSON-ready dict (lengths in m, speeds in m/s)."""
    kin = kin or G1Kinematics()
    qpos = np.asarray(qpos, dtype=float)
    hc = np.asarray(human_contacts, dtype=bool)
    if hc.shape != (len(qpos), 4):
        from meshmimic_envs.errors import InvalidMotion

        raise InvalidMotion(f"human_contacts has shape {hc.shape}, expected ({len(qpos)}, 4)")
    depth = penetration_depth(qpos, terrain, kin)
    toe = toe_positions(qpos, kin)  # (T, 2, 3)
    # speed over each step t-1 -> t whose both frames the human foot is in contact: a touchdown or
    # lift-off step is not sliding
    toe_speed = np.linalg.norm(np.diff(toe[..., :2], axis=0), axis=-1) * fps  # (T-1, 2)
    foot_c = hc[1:, :2] & hc[:-1, :2]
    speeds = toe_speed[foot_c]
    clear = end_effector_clearance(qpos, terrain, kin)  # (T, 4)
    reproduced = clear < CONTACT_DISTANCE  # (T, 4)
    hand_speed = horizontal_speed(end_effector_positions(qpos, kin)[:, 2:], fps)  # (T, 2)
    reproduced[:, 2:] &= hand_speed < HAND_CONTACT_SPEED
    kept = reproduced[hc]
    lim = kin.joint_limits
    qj = qpos[:, 7:]
    excess = np.maximum(lim[:, 0] - qj, qj - lim[:, 1]).max(axis=1)
    vel = np.abs(np.diff(qj, axis=0)) * fps
    vel_ratio = (vel / kin.velocity_limits).max(axis=1) if len(vel) else np.zeros(0)
    feet, hands = hc[:, :2], hc[:, 2:]
    not_measured = {}
    if not hc.any():
        not_measured["contact_preservation"] = "the human motion has no contacts to preserve"
    if not feet.any():
        not_measured["contact_preservation_feet"] = "the human feet touch nothing"
    if not hands.any():
        not_measured["contact_preservation_hands"] = "the human hands touch nothing"
    if not len(speeds):
        not_measured["foot_sliding"] = "no step with a human foot in contact at both frames"
    return {
        "frames": int(len(qpos)),
        "fps": float(fps),
        "penetration_max_m": float(depth.max()),
        "penetration_mean_m": float(depth.mean()),
        "penetration_frames_over_1cm": float(np.mean(depth > PENETRATION_DEPTH)),
        "foot_contact_steps": int(foot_c.sum()),
        "foot_sliding_fraction": float(np.mean(speeds > SLIDING_SPEED)) if len(speeds) else None,
        "foot_sliding_mean_speed_mps": float(speeds.mean()) if len(speeds) else None,
        "human_contacts": int(hc.sum()),
        "contact_preservation": float(kept.mean()) if len(kept) else None,
        "contact_preservation_feet": float(np.mean(reproduced[:, :2][feet]))
        if feet.any()
        else None,
        "contact_preservation_hands": float(np.mean(reproduced[:, 2:][hands]))
        if hands.any()
        else None,
        "joint_limit_violation_frames": float(np.mean(excess > 1e-6)),
        "joint_limit_violation_max_rad": float(max(excess.max(), 0.0)),
        "velocity_limit_violation_frames": float(np.mean(vel_ratio > 1.0))
        if len(vel_ratio)
        else 0.0,
        "velocity_limit_max_ratio": float(vel_ratio.max()) if len(vel_ratio) else 0.0,
        "seconds_per_frame": None if seconds_per_frame is None else float(seconds_per_frame),
        "not_measured": not_measured,
    }
