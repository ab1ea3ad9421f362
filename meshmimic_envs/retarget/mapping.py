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
    keypoints: np.ndarray, *, softness: float = 0.03, sigma_frames: float = 3.0
) -> np.ndarray:
    """``(T, 3)`` scaling centre near the supporting foot: a soft-min over the foot keypoints'
    heights.

    ``a_t = sum_i w_i p_i / sum_i w_i`` with ``w_i = exp(-(z_i - min_j z_j) / softness)`` over both
    ankles and toes, smoothed over time (Gaussian, ``sigma_frames``). Continuous in time, unlike the
    lowest foot.
    """
    idx = [KEYPOINT_PARTS.index(p) for pair in FOOT_PARTS for p in pair]
    feet = keypoints[:, idx]  # (T, 4, 3)
    z = feet[..., 2]
    w = np.exp(-(z - z.min(axis=1, keepdims=True)) / softness)
    anchor = (w[..., None] * feet).sum(axis=1) / w.sum(axis=1)[:, None]
    if sigma_frames > 0 and len(anchor) > 1:
        anchor = gaussian_filter1d(anchor, sigma_frames, axis=0, mode="nearest")
    return anchor


def scale_keypoints(
    keypoints: np.ndarray, scale: float, about: Literal["feet", "origin"] = "feet"
) -> np.ndarray:
    """Scaled keypoints ``a_t + s (p - a_t)``: about the supporting foot (``"feet"``) or the
    origin."""
    if about == "origin":
        return keypoints * scale
    anchor = foot_anchor(keypoints)[:, None, :]
    return anchor + scale * (keypoints - anchor)
