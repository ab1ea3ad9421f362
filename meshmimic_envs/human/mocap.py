"""The 53-joint optical mocap skeleton of the climbing sequences (holosoma-retargeting's demo data).

Files are ``(T, 53, 3)`` float arrays of joint positions in metres, z up, at 120 Hz. The joint order
is that of the capture's skeleton (a MotionBuilder-style hierarchy with finger joints and two extra
foot markers).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from meshmimic_envs.assets import climb_motion_file
from meshmimic_envs.errors import InvalidMotion
from meshmimic_envs.human.motion import HumanMotion

MOCAP53_FPS = 120.0

_FINGERS = ("Thumb", "Index", "Middle", "Ring", "Pinky")
MOCAP53_JOINTS: tuple[str, ...] = (
    ("Hips", "Spine", "Spine1", "Neck", "Head")
    + tuple(
        name
        for side in ("Left", "Right")
        for name in (f"{side}Shoulder", f"{side}Arm", f"{side}ForeArm", f"{side}Hand")
        + tuple(f"{side}Hand{f}{k}" for f in _FINGERS for k in (1, 2, 3))
    )
    + tuple(f"{s}{n}" for s in ("Left", "Right") for n in ("UpLeg", "Leg", "Foot", "ToeBase"))
    + ("LeftFootMod", "RightFootMod")
)
"""Joint names of the 53-joint mocap skeleton, in file order."""

MOCAP53_PARTS: dict[str, str] = {
    "pelvis": "Hips",
    "spine": "Spine1",
    "head": "Head",
    "left_shoulder": "LeftArm",
    "left_elbow": "LeftForeArm",
    "left_hand": "LeftHand",
    "right_shoulder": "RightArm",
    "right_elbow": "RightForeArm",
    "right_hand": "RightHand",
    "left_hip": "LeftUpLeg",
    "left_knee": "LeftLeg",
    "left_ankle": "LeftFoot",
    "left_toe": "LeftToeBase",
    "right_hip": "RightUpLeg",
    "right_knee": "RightLeg",
    "right_ankle": "RightFoot",
    "right_toe": "RightToeBase",
}
"""Common body part -> mocap joint."""


def load_mocap_npy(path: str | os.PathLike, *, fps: float = MOCAP53_FPS) -> HumanMotion:
    """Load a ``(T, 53, 3)`` mocap ``.npy`` (metres, z up) as a :class:`HumanMotion`.

    Raises:
        InvalidMotion: the file is unreadable, has the wrong shape or holds non-finite values.
    """
    path = Path(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise InvalidMotion(f"{path}: not a readable .npy array: {exc}") from exc
    if arr.ndim != 3 or arr.shape[1:] != (len(MOCAP53_JOINTS), 3):
        raise InvalidMotion(
            f"{path}: joint positions have shape {arr.shape}, "
            f"expected (T, {len(MOCAP53_JOINTS)}, 3) for the 53-joint mocap skeleton"
        )
    return HumanMotion(MOCAP53_JOINTS, arr, fps, dict(MOCAP53_PARTS), source=str(path))


def load_climb(index: int) -> HumanMotion:
    """Real climbing sequence ``index`` (0..4) from holosoma-retargeting 0.1.0 (Apache-2.0), 120
    Hz."""

    motion = load_mocap_npy(climb_motion_file(index))
    return HumanMotion(
        motion.joint_names,
        motion.positions,
        motion.fps,
        motion.parts,
        source=f"holosoma-retargeting==0.1.0 demo_data/climb/mocap_climb_seq_{index} (Apache-2.0)",
    )
