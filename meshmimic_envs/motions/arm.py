"""Freeing one arm of a capture: its elbow and wrist replaced by a donor frame's (JCD1's descent).

During an interval, one arm's elbow and wrist are replaced by those of another frame of the same
capture (the donor), expressed in the torso frame and carried rigidly with the torso, cross-faded
in and out; the shoulder stays as captured. :func:`best_donor` ranks donor frames by how far the
carried arm keeps from the terrain.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion
from meshmimic_envs.motions.ik import two_bone_ik
from meshmimic_envs.motions.skeleton import BODY_INDEX, to_body_parts
from meshmimic_envs.motions.trajectory import min_jerk


def _torso_axes(pos: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` torso frames (columns: forward, left, up) of poses (T, 17, 3): left along the
    shoulder line, up along pelvis -> spine made orthogonal to it."""
    y = pos[:, BODY_INDEX["left_shoulder"]] - pos[:, BODY_INDEX["right_shoulder"]]
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    z = pos[:, BODY_INDEX["spine"]] - pos[:, BODY_INDEX["pelvis"]]
    z -= np.sum(z * y, axis=-1, keepdims=True) * y
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


@dataclass(frozen=True, kw_only=True)
class ArmEdit:
    """One arm freed by :func:`free_arm`."""

    side: str
    """left or right."""
    start: float
    """Start of the fade-in, s (motion clock)."""
    end: float
    """End of the fade-out, s."""
    fade: float
    """Duration of each fade, s."""
    donor: float
    """Time of the frame whose arm (in its torso frame) replaces the captured one, s."""


def free_arm(motion: HumanMotion, edit: ArmEdit) -> HumanMotion:
    """``motion`` with ``edit.side``'s elbow and wrist replaced between ``edit.start`` and
    ``edit.end`` by the donor frame's, carried rigidly with the torso (:func:`_torso_axes`, origin
    at the captured shoulder) and cross-faded in and out over ``edit.fade`` s (minimum-jerk weights,
    length-keeping IK as in :func:`blend_poses`)."""
    if edit.side not in ("left", "right"):
        raise InvalidConfig(f"free_arm: side must be 'left' or 'right', got {edit.side!r}")
    m = to_body_parts(motion)
    pos = m.positions.copy()
    t = np.arange(m.num_frames) / m.fps
    if not (0 <= edit.start < edit.end <= t[-1] and 0 < 2 * edit.fade <= edit.end - edit.start):
        raise InvalidConfig(f"free_arm: bad interval {edit} for a {t[-1]:.2f} s motion")
    k = int(round(edit.donor * m.fps))
    if not 0 <= k < m.num_frames:
        raise InvalidConfig(f"free_arm: donor time {edit.donor} s outside the motion")
    sh, el, wr = (BODY_INDEX[f"{edit.side}_{j}"] for j in ("shoulder", "elbow", "hand"))
    axes = _torso_axes(pos)
    offsets = (pos[k, [el, wr]] - pos[k, sh]) @ axes[k]  # donor arm in its torso frame
    carried = pos[:, sh, None] + np.einsum("tij,kj->tki", axes, offsets)
    w = np.minimum(min_jerk((t - edit.start) / edit.fade), min_jerk((edit.end - t) / edit.fade))
    wrist = (1 - w[:, None]) * pos[:, wr] + w[:, None] * carried[:, 1]
    elbow_mix = (1 - w[:, None]) * pos[:, el] + w[:, None] * carried[:, 0]
    l1 = np.linalg.norm(pos[:, el] - pos[:, sh], axis=-1)
    l2 = np.linalg.norm(pos[:, wr] - pos[:, el], axis=-1)
    sel = w > 0
    e, h = two_bone_ik(
        pos[sel, sh], wrist[sel], l1[sel, None], l2[sel, None], elbow_mix[sel] - pos[sel, sh]
    )
    pos[sel, el], pos[sel, wr] = e, h
    source = (
        f"{m.source}; {edit.side} arm edited {edit.start:.2f}-{edit.end:.2f} s (the arm of "
        f"t = {edit.donor:.2f} s, carried with the torso)"
    )
    return HumanMotion(BODY_PARTS, pos, m.fps, dict(m.parts), source)


def arm_clearance(motion: HumanMotion, terrain, side: str, samples: int = 5) -> np.ndarray:
    """``(T,)`` lowest terrain SDF (m) over ``samples`` points along each of ``side``'s upper arm
    and forearm, elbow and wrist included."""
    m = to_body_parts(motion)
    s = np.linspace(0.0, 1.0, samples)[:, None]
    sh, el, wr = (m.positions[:, BODY_INDEX[f"{side}_{j}"]] for j in ("shoulder", "elbow", "hand"))
    pts = np.concatenate(
        [sh[:, None] + s[None] * (el - sh)[:, None], el[:, None] + s[None] * (wr - el)[:, None]],
        axis=1,
    )[:, 1:]  # (T, P, 3), shoulder excluded
    dist, _ = terrain.sdf(pts.reshape(-1, 3))
    return np.asarray(dist).reshape(pts.shape[:2]).min(axis=1)


def best_donor(
    motion: HumanMotion, terrain, edit: ArmEdit, candidates: np.ndarray
) -> tuple[float, float]:
    """The donor time among ``candidates`` (s) whose carried arm keeps the farthest from the
    terrain over the fully edited part of ``edit``, and that clearance (m)."""
    t0, t1 = edit.start + edit.fade, edit.end - edit.fade
    lo, hi = int(np.ceil(t0 * motion.fps)), int(np.floor(t1 * motion.fps)) + 1
    best = (float("nan"), -np.inf)
    for c in candidates:
        edited = free_arm(motion, replace(edit, donor=float(c)))
        clear = float(arm_clearance(edited.slice(lo, hi), terrain, edit.side).min())
        if clear > best[1] + 1e-9:
            best = (float(c), clear)
    return best
