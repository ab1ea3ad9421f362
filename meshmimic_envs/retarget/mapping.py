"""Human body parts -> G1 keypoints, and scaling of the human to the robot by the height ratio.

Each common body part (:data:`meshmimic_envs.human.BODY_PARTS`) maps to a point fixed on a G1 body:
the body origin plus an offset in the body frame (m). The G1's joint centres (hip pitch, knee, ankle
roll, shoulder roll, elbow, wrist) sit where the human joints of the same name are; the head, chest
and toe points are offsets measured on the mjlab G1 in its default stance.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.ndimage import gaussian_filter1d

from meshmimic_envs.errors import NameNotFound
from meshmimic_envs.human import BODY_PARTS, HumanMotion

KEYPOINT_MAP: dict[str, tuple[str, tuple[float, float, float]]] = {
    "pelvis": ("pelvis", (0.0, 0.0, 0.0)),
    "spine": ("torso_link", (0.0, 0.0, 0.2)),
    "head": ("torso_link", (0.0, 0.0, 0.43)),
    "left_shoulder": ("left_shoulder_roll_link", (0.0, 0.0, 0.0)),
    "left_elbow": ("left_elbow_link", (0.0, 0.0, 0.0)),
    "left_hand": ("left_wrist_yaw_link", (0.0, 0.0, 0.0)),
    "right_shoulder": ("right_shoulder_roll_link", (0.0, 0.0, 0.0)),
    "right_elbow": ("right_elbow_link", (0.0, 0.0, 0.0)),
    "right_hand": ("right_wrist_yaw_link", (0.0, 0.0, 0.0)),
    "left_hip": ("left_hip_pitch_link", (0.0, 0.0, 0.0)),
    "left_knee": ("left_knee_link", (0.0, 0.0, 0.0)),
    "left_ankle": ("left_ankle_roll_link", (0.0, 0.0, 0.0)),
    "left_toe": ("left_ankle_roll_link", (0.1, 0.0, -0.025)),
    "right_hip": ("right_hip_pitch_link", (0.0, 0.0, 0.0)),
    "right_knee": ("right_knee_link", (0.0, 0.0, 0.0)),
    "right_ankle": ("right_ankle_roll_link", (0.0, 0.0, 0.0)),
    "right_toe": ("right_ankle_roll_link", (0.1, 0.0, -0.025)),
}
"""Body part -> (G1 body, offset in that body's frame, m)."""

KEYPOINT_PARTS: tuple[str, ...] = tuple(p for p in BODY_PARTS if p in KEYPOINT_MAP)
"""The body parts the retargeter matches, in keypoint order."""

FOOT_PARTS = (("left_ankle", "left_toe"), ("right_ankle", "right_toe"))
HAND_PARTS = ("left_hand", "right_hand")


def check_parts(motion: HumanMotion) -> None:
    """Raise :class:`NameNotFound` if ``motion`` lacks a body part the retargeter needs."""
    for part in KEYPOINT_PARTS:
        if part not in motion.parts:
            raise NameNotFound(
                "body part",
                part,
                sorted(motion.parts),
                f"{motion.source or 'HumanMotion'} (the retargeter needs {list(KEYPOINT_PARTS)})",
            )


def human_keypoints(motion: HumanMotion) -> np.ndarray:
    """``(T, K, 3)`` positions of :data:`KEYPOINT_PARTS`, m, world frame."""
    check_parts(motion)
    return motion.part_positions(KEYPOINT_PARTS)


def height_ratio(motion: HumanMotion, robot_height: float) -> float:
    """``robot_height / human height`` (height from :meth:`HumanMotion.height`)."""
    return float(robot_height / motion.height())


def foot_anchor(
    keypoints: np.ndarray,
    *,
    softness: float = 0.03,
    sigma_frames: float = 3.0,
    clearance: np.ndarray | None = None,
) -> np.ndarray:
    """``(T, 3)`` scaling centre at the support: a soft-min over the foot keypoints' heights, or the
    supporting hand while both feet are off the terrain.

    ``a_t = sum_i w_i p_i / sum_i w_i`` with ``w_i = exp(-(z_i - min_j z_j) / softness)`` over
    both ankles and toes. With ``clearance`` ((T, K) distance of every keypoint to the terrain, m),
    a hand takes over while it rests on a surface and no foot is near one (a vault, a hang):
    ``a_t <- (1 - g) a_t + g p_hand`` with ``g = clip((c_feet - 0.10) / 0.05, 0, 1) *
    clip((0.10 - c_hand) / 0.03, 0, 1)``, ``c_feet`` the lowest foot clearance and ``c_hand`` the
    lower hand's. Smoothed over time (Gaussian, ``sigma_frames``): continuous, unlike the lowest
    foot.
    """
    idx = [KEYPOINT_PARTS.index(p) for pair in FOOT_PARTS for p in pair]
    feet = keypoints[:, idx]  # (T, 4, 3)
    z = feet[..., 2]
    w = np.exp(-(z - z.min(axis=1, keepdims=True)) / softness)
    anchor = (w[..., None] * feet).sum(axis=1) / w.sum(axis=1)[:, None]
    if clearance is not None:
        hands = [KEYPOINT_PARTS.index(p) for p in HAND_PARTS]
        c_feet = clearance[:, idx].min(axis=1)
        c_hands = clearance[:, hands]  # (T, 2)
        lower = np.argmin(c_hands, axis=1)
        c_hand = c_hands[np.arange(len(c_hands)), lower]
        gate = np.clip((c_feet - 0.10) / 0.05, 0, 1) * np.clip((0.10 - c_hand) / 0.03, 0, 1)
        hand_pos = keypoints[np.arange(len(keypoints)), np.asarray(hands)[lower]]
        anchor = (1 - gate[:, None]) * anchor + gate[:, None] * hand_pos
    if sigma_frames > 0 and len(anchor) > 1:
        anchor = gaussian_filter1d(anchor, sigma_frames, axis=0, mode="nearest")
    return anchor


def scale_keypoints(
    keypoints: np.ndarray, scale: float, about: Literal["feet", "origin"] = "feet", terrain=None
) -> np.ndarray:
    """Scaled keypoints ``a_t + s (p - a_t)``: about the support (``"feet"``, see
    :func:`foot_anchor`; with ``terrain``, a supporting hand counts) or the origin."""
    if about == "origin":
        return keypoints * scale
    clearance = None
    if terrain is not None:
        t, k = keypoints.shape[:2]
        clearance = terrain.sdf(keypoints.reshape(-1, 3))[0].reshape(t, k)
    anchor = foot_anchor(keypoints, clearance=clearance)[:, None, :]
    return anchor + scale * (keypoints - anchor)
