"""Length-keeping cross-fades of poses on the common body parts, and splicing two motions.

Cross-fades keep segment lengths: positions are mixed ``(1 - w) a + w b``, then the trunk joints
are pushed back to their (mixed) distance from their parent and each limb is re-solved by two-bone
IK towards its mixed end joint, its mixed middle joint giving the bending plane. End joints
(wrists, ankles) are thus exactly the mixed positions: two standing feet that agree stay put.
"""

from __future__ import annotations

import numpy as np

from meshmimic_envs.errors import InvalidConfig, InvalidMotion
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion
from meshmimic_envs.motions.ik import two_bone_ik
from meshmimic_envs.motions.skeleton import BODY_INDEX, segment_length
from meshmimic_envs.motions.trajectory import min_jerk

_TRUNK = (  # (parent, child) in order from the pelvis out; lengths are re-imposed along these
    ("pelvis", "spine"),
    ("spine", "head"),
    ("spine", "left_shoulder"),
    ("spine", "right_shoulder"),
    ("pelvis", "left_hip"),
    ("pelvis", "right_hip"),
)
_LIMBS = tuple(
    (f"{s}_{a}", f"{s}_{b}", f"{s}_{c}")
    for s in ("left", "right")
    for a, b, c in (("shoulder", "elbow", "hand"), ("hip", "knee", "ankle"))
)
_TOES = (("left_ankle", "left_toe"), ("right_ankle", "right_toe"))


def blend_poses(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Length-keeping cross-fade of poses ``a`` and ``b`` (T, 17, 3) with weights ``w`` (T,) in
    [0, 1] (0: ``a``, 1: ``b``); see the module docstring for the method."""
    w = np.asarray(w, float)[:, None]
    mix = (1 - w[..., None]) * a + w[..., None] * b
    out = mix.copy()

    def length(p: str, c: str) -> np.ndarray:
        return ((1 - w) * segment_length(a, p, c)[:, None] + w * segment_length(b, p, c)[:, None])[
            :, 0
        ]

    for parent, child in _TRUNK:
        d = mix[:, BODY_INDEX[child]] - mix[:, BODY_INDEX[parent]]
        d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        out[:, BODY_INDEX[child]] = out[:, BODY_INDEX[parent]] + length(parent, child)[:, None] * d
    for root, mid, end in _LIMBS:
        pole = mix[:, BODY_INDEX[mid]] - out[:, BODY_INDEX[root]]
        l1, l2 = length(root, mid)[:, None], length(mid, end)[:, None]
        m, e = two_bone_ik(out[:, BODY_INDEX[root]], mix[:, BODY_INDEX[end]], l1, l2, pole)
        out[:, BODY_INDEX[mid]], out[:, BODY_INDEX[end]] = m, e
    for ankle, toe in _TOES:
        d = mix[:, BODY_INDEX[toe]] - mix[:, BODY_INDEX[ankle]]
        d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        out[:, BODY_INDEX[toe]] = out[:, BODY_INDEX[ankle]] + length(ankle, toe)[:, None] * d
    return out


def splice(first: HumanMotion, second: HumanMotion, *, blend: float) -> HumanMotion:
    """``first`` then ``second``, the last ``blend`` s of ``first`` cross-faded (minimum-jerk
    weight, :func:`blend_poses`) into the first ``blend`` s of ``second``.

    Both motions must be on :data:`BODY_PARTS` at the same frame rate and in the same world frame;
    the result has ``len(first) + len(second) - n`` frames for an overlap of ``n = round(blend *
    fps) + 1`` frames.
    """
    for m in (first, second):
        if m.joint_names != BODY_PARTS:
            raise InvalidMotion(f"splice: {m.source!r} is not on BODY_PARTS (use to_body_parts)")
    if abs(first.fps - second.fps) > 1e-9:
        raise InvalidMotion(f"splice: frame rates differ ({first.fps} and {second.fps} Hz)")
    n = int(round(blend * first.fps)) + 1
    most = min(first.num_frames, second.num_frames)
    if not 2 <= n <= most:
        raise InvalidConfig(f"splice: a blend of {blend} s is {n} frames; it needs 2..{most}")
    w = min_jerk(np.arange(n) / (n - 1))
    mid = blend_poses(first.positions[-n:], second.positions[:n], w)
    pos = np.concatenate([first.positions[:-n], mid, second.positions[n:]])
    return HumanMotion(BODY_PARTS, pos, first.fps, {p: p for p in BODY_PARTS}, second.source)
