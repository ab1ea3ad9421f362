"""The skeleton an authored motion is solved on, and how to measure one on a capture.

A skeleton here is the 17 common body parts (:data:`BODY_PARTS`) with constant segment lengths and
offsets (:class:`AuthoredSkeleton`, default a 1.7 m person); :func:`skeleton_of` measures the one a
captured subject has, so that an authored motion can be spliced onto that capture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshmimic_envs.errors import InvalidConfig, InvalidMotion
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion

# Segment lengths and offsets of a 1.7 m person, m (round figures after Winter's anthropometric
# tables).
THIGH = 0.42
SHANK = 0.42
ANKLE_HEIGHT = 0.066
FOOT_VEC = np.array([0.13, 0.0, -0.036])  # ankle -> toe joint, foot frame (flat: toe 3 cm up)
HIP_OFFSET = np.array([0.0, 0.09, -0.05])  # pelvis -> left hip, pelvis frame (right: y mirrored)
SPINE_OFFSET = np.array([0.0, 0.0, 0.30])  # pelvis -> spine (chest), pelvis frame
SHOULDER_OFFSET = np.array([0.0, 0.18, 0.15])  # spine -> left shoulder, chest frame
HEAD_OFFSET = np.array([0.02, 0.0, 0.30])  # spine -> head, chest frame
UPPER_ARM = 0.30
FOREARM = 0.26
HAND_RADIUS = 0.04
"""Wrist height above a surface the hand rests on, m (the proxy's hand sphere radius)."""
STAND_PELVIS_Z = 0.94
"""Pelvis height standing, knees slightly bent, m (straight legs: 0.956)."""


@dataclass(frozen=True, kw_only=True)
class AuthoredSkeleton:
    """Segment lengths and offsets of the skeleton an authored motion is solved on (m; offsets in
    the pelvis, chest or foot frame: x forward, y left, z up; right side mirrored in y).

    The default is the 1.7 m person above; :func:`skeleton_of` measures
    one on a captured subject, so that an authored motion can be spliced onto that capture.
    """

    thigh: float = THIGH
    """Hip to knee, m."""
    shank: float = SHANK
    """Knee to ankle, m."""
    ankle_height: float = ANKLE_HEIGHT
    """Ankle joint above the sole of a flat foot, m."""
    foot_vec: tuple[float, float, float] = tuple(float(v) for v in FOOT_VEC)
    """Ankle to toe joint, foot frame, m."""
    hip_offset: tuple[float, float, float] = tuple(float(v) for v in HIP_OFFSET)
    """Pelvis to left hip, pelvis frame, m."""
    spine_offset: tuple[float, float, float] = tuple(float(v) for v in SPINE_OFFSET)
    """Pelvis to spine (chest), pelvis frame, m."""
    shoulder_offset: tuple[float, float, float] = tuple(float(v) for v in SHOULDER_OFFSET)
    """Spine to left shoulder, chest frame, m."""
    head_offset: tuple[float, float, float] = tuple(float(v) for v in HEAD_OFFSET)
    """Spine to head, chest frame, m."""
    upper_arm: float = UPPER_ARM
    """Shoulder to elbow, m."""
    forearm: float = FOREARM
    """Elbow to wrist, m."""
    stand_pelvis_z: float = STAND_PELVIS_Z
    """Pelvis height above the floor standing, m."""

    def __post_init__(self) -> None:
        lengths = (self.thigh, self.shank, self.upper_arm, self.forearm, self.stand_pelvis_z)
        if not all(np.isfinite(v) and v > 0 for v in lengths) or not self.ankle_height >= 0:
            raise InvalidConfig(f"AuthoredSkeleton: segment lengths must be > 0, got {self}")


DEFAULT_SKELETON = AuthoredSkeleton()
"""The 1.7 m person every authored scene motion uses unless told otherwise."""

BODY_INDEX = {p: k for k, p in enumerate(BODY_PARTS)}
"""Body part -> its joint index in a motion on :data:`BODY_PARTS`."""


def to_body_parts(motion: HumanMotion) -> HumanMotion:
    """``motion`` reduced to its :data:`BODY_PARTS` (joints named as the parts, ``parts`` the
    identity)."""
    missing = [p for p in BODY_PARTS if p not in motion.parts]
    if missing:
        raise InvalidMotion(
            f"{motion.source or 'HumanMotion'}: body parts {missing} are not mapped; splicing "
            "needs all of BODY_PARTS"
        )
    return HumanMotion(
        BODY_PARTS,
        motion.part_positions(BODY_PARTS),
        motion.fps,
        {p: p for p in BODY_PARTS},
        motion.source,
    )


def segment_length(pos: np.ndarray, a: str, b: str) -> np.ndarray:
    """Distance (m) between body parts ``a`` and ``b`` of poses ``pos`` (..., 17, 3)."""
    return np.linalg.norm(pos[..., BODY_INDEX[b], :] - pos[..., BODY_INDEX[a], :], axis=-1)


def heading(pos: np.ndarray) -> np.ndarray:
    """Heading yaw (rad) of poses ``pos`` (..., 17, 3): the normal of the hip line in the ground
    plane, ``atan2(-h_x, h_y)`` for ``h = left_hip - right_hip`` (0: facing +x)."""
    h = pos[..., BODY_INDEX["left_hip"], :] - pos[..., BODY_INDEX["right_hip"], :]
    return np.arctan2(-h[..., 0], h[..., 1])


def skeleton_of(motion: HumanMotion, *, frame: int, support_z: float) -> AuthoredSkeleton:
    """The :class:`AuthoredSkeleton` of a captured subject.

    Segment lengths are medians over all frames (left and right averaged); the hip and shoulder
    offsets put the joints at half the measured hip and shoulder widths, with the measured distance
    from the pelvis or spine; the foot (ankle height above the sole, toe drop below the ankle) and
    the standing pelvis height are measured at ``frame``, where the subject stands flat-footed on a
    surface at height ``support_z`` (m).
    """
    pos = to_body_parts(motion).positions
    if not 0 <= frame < len(pos):
        raise InvalidConfig(f"skeleton_of: frame {frame} outside 0..{len(pos) - 1}")

    def both(a: str, b: str) -> float:
        return float(
            np.mean(
                [np.median(segment_length(pos, f"{s}_{a}", f"{s}_{b}")) for s in ("left", "right")]
            )
        )

    hip_half = float(np.median(segment_length(pos, "left_hip", "right_hip"))) / 2
    pelvis_hip = float(
        np.mean([np.median(segment_length(pos, "pelvis", f"{s}_hip")) for s in ("left", "right")])
    )
    sh_half = float(np.median(segment_length(pos, "left_shoulder", "right_shoulder"))) / 2
    spine_sh = float(
        np.mean(
            [np.median(segment_length(pos, "spine", f"{s}_shoulder")) for s in ("left", "right")]
        )
    )
    spine_head = float(np.median(segment_length(pos, "spine", "head")))
    p = pos[frame]
    ankle_z = np.mean([p[BODY_INDEX["left_ankle"], 2], p[BODY_INDEX["right_ankle"], 2]])
    toe_z = np.mean([p[BODY_INDEX["left_toe"], 2], p[BODY_INDEX["right_toe"], 2]])
    foot = both("ankle", "toe")
    drop = float(np.clip(ankle_z - toe_z, 0.0, 0.9 * foot))
    head_dir = HEAD_OFFSET / np.linalg.norm(HEAD_OFFSET)
    return AuthoredSkeleton(
        thigh=both("hip", "knee"),
        shank=both("knee", "ankle"),
        ankle_height=float(ankle_z - support_z),
        foot_vec=(float(np.sqrt(foot**2 - drop**2)), 0.0, -drop),
        hip_offset=(0.0, hip_half, -float(np.sqrt(max(pelvis_hip**2 - hip_half**2, 0.0)))),
        spine_offset=(0.0, 0.0, float(np.median(segment_length(pos, "pelvis", "spine")))),
        shoulder_offset=(0.0, sh_half, float(np.sqrt(max(spine_sh**2 - sh_half**2, 0.0)))),
        head_offset=tuple(float(v) for v in spine_head * head_dir),
        upper_arm=both("shoulder", "elbow"),
        forearm=both("elbow", "hand"),
        stand_pelvis_z=float(p[BODY_INDEX["pelvis"], 2] - support_z),
    )
