"""Splicing an authored jump in front of a capture (JCD1's first part).

The authored jump is solved on the captured subject's own segment lengths
(:func:`~meshmimic_envs.motions.skeleton.skeleton_of`), its landing feet and final pelvis are those
of the capture's first frame, and it is placed rigidly (a yaw about z and a translation) so that
its final standing pose coincides with that frame. The last ``blend`` seconds of the jump (standing
still on the box) are cross-faded into the first ``blend`` seconds of the capture
(:func:`~meshmimic_envs.motions.blend.splice`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion
from meshmimic_envs.motions.blend import splice
from meshmimic_envs.motions.ik import rot_z
from meshmimic_envs.motions.jump import author_jump_onto_box
from meshmimic_envs.motions.skeleton import BODY_INDEX, heading, skeleton_of, to_body_parts


def _exit_distance(box, point_xy: np.ndarray, direction_xy: np.ndarray) -> float:
    """Distance from ``point_xy`` (inside the footprint of ``box``) along ``direction_xy`` to the
    footprint's boundary, m."""
    r = box.rotation[:2, :2]
    p = r.T @ (point_xy - np.asarray(box.center[:2]))
    d = r.T @ direction_xy
    half = np.asarray(box.half_extents[:2])
    if np.any(np.abs(p) >= half):
        raise InvalidConfig(f"the landing point {point_xy.round(3)} is not over the box {box}")
    steps = [(np.sign(d[k]) * half[k] - p[k]) / d[k] for k in range(2) if abs(d[k]) > 1e-9]
    return float(min(steps))


@dataclass(frozen=True, kw_only=True)
class PrependJump:
    """The keyword arguments of :func:`prepend_jump_onto_box`, as a scene recipe gives them."""

    box_index: int
    """Box of the terrain the jump lands on (the capture's first frame stands on it)."""
    blend: float = 0.5
    """Cross-fade from the jump into the capture, s."""
    takeoff_gap: float = 0.35
    """Takeoff feet's centre before the box edge the jump crosses, m."""
    apex_above_landing: float = 0.12
    """Pelvis apex above its landing height, m."""
    landing_reach: float = 1.0
    """Factor on the hands' forward reach at landing (less for an obstacle in front)."""
    landing_lean: float = 1.0
    """Factor on the torso's forward lean at landing."""


@dataclass(frozen=True, kw_only=True)
class SpliceReport:
    """What :func:`prepend_jump_onto_box` did, for the scene card."""

    jump_frames: int
    """Frames of the authored jump before the cross-fade (at the capture's rate)."""
    blend_frames: int
    """Frames of the cross-fade."""
    yaw: float
    """Rotation of the authored jump about z, rad."""
    translation: tuple[float, float, float]
    """Translation of the authored jump, m."""
    landing_depth: float
    """Landing feet's centre beyond the box edge the jump crosses, m."""
    takeoff_gap: float
    """Takeoff feet's centre before that edge, m."""
    max_foot_speed_in_blend: float
    """Largest ankle or toe speed (3-D) during the cross-fade, m/s."""
    max_foot_penetration: float
    """Deepest ankle/toe joint below the terrain surface over the jump and the cross-fade, m
    (>= 0)."""
    skeleton: dict
    """The :class:`AuthoredSkeleton` measured on the capture."""


def prepend_jump_onto_box(
    capture: HumanMotion,
    terrain,
    *,
    box_index: int,
    blend: float = 0.5,
    takeoff_gap: float = 0.35,
    apex_above_landing: float = 0.12,
    landing_reach: float = 1.0,
    landing_lean: float = 1.0,
) -> tuple[HumanMotion, SpliceReport]:
    """An authored two-footed jump from the ground onto box ``box_index`` of ``terrain``, ending in
    the capture's first frame, then the capture.

    The capture's first frame must stand on that box. The jump comes from behind the subject (its
    heading reversed), takes off ``takeoff_gap`` m (feet centre) before the box edge it crosses and
    lands where the capture's feet are, with the capture's stance (feet offsets and yaws) and
    standing pelvis; its skeleton is the capture's (:func:`skeleton_of`). The box is where the
    terrain has it: the jump is placed, the terrain is not moved.

    Raises:
        InvalidConfig: the first frame does not stand on the box, or the jump cannot be authored.
        InvalidMotion: body parts are missing.
    """
    cap = to_body_parts(capture)
    box = terrain.boxes[box_index]
    top = box.top_height
    p0 = cap.positions[0]
    ankles = p0[[BODY_INDEX["left_ankle"], BODY_INDEX["right_ankle"]]]
    toes = p0[[BODY_INDEX["left_toe"], BODY_INDEX["right_toe"]]]
    local_xy = (ankles[:, :2] - np.asarray(box.center[:2])) @ box.rotation[:2, :2]
    over = np.all(np.abs(local_xy) < np.asarray(box.half_extents[:2]), axis=1)
    if not np.all(over & (ankles[:, 2] > top) & (ankles[:, 2] < top + 0.15)):
        raise InvalidConfig(
            f"prepend_jump_onto_box: the capture's first frame does not stand on box {box_index} "
            f"(ankles at z = {ankles[:, 2].round(3)} m, box top {top:.3f} m)"
        )
    yaw = float(heading(p0))
    r = rot_z(np.asarray(yaw))
    centre = ankles[:, :2].mean(axis=0)
    fwd = r[:2, 0]
    depth = _exit_distance(box, centre, -fwd)
    local = (ankles[:, :2] - centre) @ r[:2, :2]  # heading frame (x forward, y left)
    toe_dir = (toes - ankles)[:, :2] @ r[:2, :2]
    feet = tuple(
        (float(local[k, 0]), float(local[k, 1]), float(np.arctan2(toe_dir[k, 1], toe_dir[k, 0])))
        for k in range(2)
    )
    stand = (p0[BODY_INDEX["pelvis"], :2] - centre) @ r[:2, :2]
    skeleton = skeleton_of(cap, frame=0, support_z=top)
    # The box in the jump's frame: its extents along the heading and across it.
    hx, hy = box.half_extents[:2]
    axes = box.rotation[:2, :2].T @ r[:2, :2]  # box-frame components of fwd and left
    along = 2 * float(abs(axes[0, 0]) * hx + abs(axes[1, 0]) * hy)
    across = 2 * float(abs(axes[0, 1]) * hx + abs(axes[1, 1]) * hy)
    jump, plan = author_jump_onto_box(
        box_height=top,
        box_front_x=takeoff_gap,
        box_depth=max(along, depth + 0.1),
        box_width=across,
        apex_above_landing=apex_above_landing,
        fps=cap.fps,
        skeleton=skeleton,
        landing_depth=depth,
        feet=feet,
        stand_offset=(float(stand[0]), float(stand[1])),
        landing_reach=landing_reach,
        landing_lean=landing_lean,
    )
    # Rigid placement: the jump's last pelvis (heading +x) onto the capture's first pelvis.
    end = jump.positions[-1, BODY_INDEX["pelvis"]]
    translation = np.array([*(p0[BODY_INDEX["pelvis"], :2] - r[:2, :2] @ end[:2]), 0.0])
    placed = jump.transformed(rotation=r, translation=translation)
    out = splice(placed, cap, blend=blend)
    n_blend = int(round(blend * cap.fps)) + 1
    n_jump = placed.num_frames - n_blend
    feet_idx = [BODY_INDEX[p] for p in ("left_ankle", "right_ankle", "left_toe", "right_toe")]
    blend_feet = out.positions[n_jump - 1 : n_jump + n_blend + 1, feet_idx]
    speed = np.linalg.norm(np.diff(blend_feet, axis=0), axis=-1) * cap.fps
    dist, _ = terrain.sdf(out.positions[: n_jump + n_blend, feet_idx].reshape(-1, 3))
    report = SpliceReport(
        jump_frames=n_jump,
        blend_frames=n_blend,
        yaw=yaw,
        translation=tuple(float(v) for v in translation),
        landing_depth=depth,
        takeoff_gap=takeoff_gap,
        max_foot_speed_in_blend=float(speed.max()),
        max_foot_penetration=float(max(0.0, -np.min(dist))),
        skeleton=asdict(skeleton),
    )
    source = f"{capture.source}, after an authored jump onto its box ({plan.name})"
    return (
        HumanMotion(BODY_PARTS, out.positions, out.fps, dict(out.parts), source),
        report,
    )
