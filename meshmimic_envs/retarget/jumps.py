"""One-frame jumps of the robot's bodies in a clip (issue 20): what stops a tracking policy.

A retargeted clip can move a body further in one frame than any human does, e.g. where a stance
foot's hold ends and the solve snaps to the unconstrained pose (CB1: the pelvis rises 15.6 cm
between frames 109 and 110 of the 50 Hz clip, 8 m/s, while the frames around it move 0.5 and 3.8
cm). Per body (the pelvis, each foot and each hand) the check reports the largest per-frame
displacement (m, and as a speed, m/s) and the largest **velocity change in one frame**
``|v_t - v_{t-1}|`` with ``v_t = (p_t - p_{t-1}) fps``, and flags the frames where that change
exceeds the body's bound.

Why the velocity change and not the displacement: a displacement bound cannot separate a jump
from a fast motion at 50 Hz. JB2's pelvis runs at a median 6.2 cm a frame (3.1 m/s), and swing
feet move 10-15 cm a frame in the committed clips' swing phases, so a 5 cm a frame bound fires on
every running or stepping frame. A jump is a velocity step: CB1's pelvis goes 0.25 -> 8.1 -> 1.9
m/s over frames 109-111. The bounds, ``JUMP_SPEED_CHANGE``, are 2.5 m/s in one 50 Hz frame
(125 m/s^2, 13 g) for the pelvis, above the peak pelvis deceleration of a human drop landing
(3-6 g), and 5 m/s for a foot or hand (250 m/s^2), above a foot stopping at touchdown from the
speeds the committed clips' swing feet reach before a landing. They are accelerations, so the
check means the same at any frame rate (a per-frame change of ``bound / fps``).
"""

from __future__ import annotations

import numpy as np

JUMP_BODIES = (
    "pelvis",
    "left_ankle_roll_link",
    "right_ankle_roll_link",
    "left_wrist_yaw_link",
    "right_wrist_yaw_link",
)
"""The bodies checked: the root and the four end effectors (G1 body names)."""
JUMP_ACCELERATION = {"pelvis": 125.0, "default": 250.0}
"""Largest velocity change a body may make per second, m/s^2 (2.5 and 5 m/s in one 50 Hz
frame); a larger one in one frame is a jump."""


def speed_change_bound(body: str, fps: float) -> float:
    """The largest velocity change of ``body`` in one frame at ``fps`` that is not a jump, m/s."""
    return JUMP_ACCELERATION.get(body, JUMP_ACCELERATION["default"]) / float(fps)


def clip_jumps(body_pos: np.ndarray, body_names, fps: float) -> dict:
    """The jump check of the module docstring on ``body_pos`` ((T, B, 3) world positions, m, at
    ``fps``; a clip's ``body_pos_w`` and ``body_names``). JSON-ready: per body of ``JUMP_BODIES``
    present, ``step_max_m`` (largest per-frame displacement) at ``step_max_frame`` (the frame it
    ends on), ``speed_max_mps``, ``step_median_m``, ``speed_change_max_mps`` at
    ``speed_change_max_frame``, ``bound_mps`` (the velocity-change bound at ``fps``) and
    ``jump_frames`` (frames whose step changes velocity by more than the bound); and
    ``jump_frames`` (union over the bodies)."""
    pos = np.asarray(body_pos, dtype=float)
    names = [str(n) for n in body_names]
    out: dict = {"fps": float(fps), "bodies": {}, "jump_frames": []}
    frames: set[int] = set()
    for body in JUMP_BODIES:
        if body not in names or len(pos) < 2:
            continue
        p = pos[:, names.index(body)]
        step = p[1:] - p[:-1]  # step t-1 -> t, row t-1
        dist = np.linalg.norm(step, axis=-1)
        change = np.linalg.norm(np.diff(step, axis=0), axis=-1) * fps  # v_t - v_{t-1}, rows t-2
        bound = speed_change_bound(body, fps)
        over = (np.flatnonzero(change > bound) + 2).tolist()
        frames.update(over)
        out["bodies"][body] = {
            "step_max_m": round(float(dist.max()), 4),
            "step_max_frame": int(dist.argmax() + 1),
            "speed_max_mps": round(float(dist.max() * fps), 3),
            "step_median_m": round(float(np.median(dist)), 4),
            "speed_change_max_mps": round(float(change.max()), 3) if len(change) else 0.0,
            "speed_change_max_frame": int(change.argmax() + 2) if len(change) else None,
            "bound_mps": round(bound, 3),
            "jump_frames": over,
        }
    out["jump_frames"] = sorted(frames)
    return out


def jump_warnings(jumps: dict) -> list[str]:
    """One warning line per body of :func:`clip_jumps` ``jumps`` with a jump frame."""
    out = []
    for body, m in jumps["bodies"].items():
        if not m["jump_frames"]:
            continue
        frames = m["jump_frames"]
        shown = ", ".join(str(f) for f in frames[:8]) + (", ..." if len(frames) > 8 else "")
        out.append(
            f"the clip jumps: the {body}'s velocity changes by up to "
            f"{m['speed_change_max_mps']:.1f} m/s in one frame (bound {m['bound_mps']:.1f} m/s "
            f"at {jumps['fps']:g} Hz) at "
            f"{len(frames)} frame(s) ({shown}); its largest step is "
            f"{m['step_max_m'] * 100:.1f} cm ({m['speed_max_mps']:.1f} m/s) at frame "
            f"{m['step_max_frame']}, a median frame moves {m['step_median_m'] * 100:.1f} cm: a "
            "policy tracking it is asked for an impossible move (a stance hold's release? "
            "docs/retarget.md 'One-frame jumps')"
        )
    return out
