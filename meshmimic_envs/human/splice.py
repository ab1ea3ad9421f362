"""Editing captured motions: an authored jump spliced in front of a capture, and one arm freed.

Both edits work on the common body parts (:data:`BODY_PARTS`), the joints an authored motion has
and every capture maps onto, so a cross-fade blends the same joints of both motions.

**Splicing** (:func:`prepend_jump_onto_box`): the authored jump is solved on the captured subject's
own segment lengths (:func:`skeleton_of`), its landing feet and final pelvis are those of the
capture's first frame, and it is placed rigidly (a yaw about z and a translation) so that its final
standing pose coincides with that frame. The last ``blend`` seconds of the jump (standing still
on the box) are cross-faded into the first ``blend`` seconds of the capture by
:func:`blend_poses`.

**Freeing an arm** (:func:`free_arm`): during an interval, one arm's elbow and wrist are replaced by
those of another frame of the same capture (the donor), expressed in the torso frame and carried
rigidly with the torso, cross-faded in and out; the shoulder stays as captured.

Cross-fades keep segment lengths: positions are mixed ``(1 - w) a + w b``, then the trunk joints
are pushed back to their (mixed) distance from their parent and each limb is re-solved by two-bone
IK towards its mixed end joint, its mixed middle joint giving the bending plane. End joints (wrists,
ankles) are thus exactly the mixed positions: two standing feet that agree stay put.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from meshmimic_envs.errors import InvalidConfig, InvalidMotion
from meshmimic_envs.human.authored import (
    HEAD_OFFSET,
    AuthoredSkeleton,
    author_jump_onto_box,
    two_bone_ik,
)
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion

_IDX = {p: k for k, p in enumerate(BODY_PARTS)}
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


def _length(pos: np.ndarray, a: str, b: str) -> np.ndarray:
    return np.linalg.norm(pos[..., _IDX[b], :] - pos[..., _IDX[a], :], axis=-1)


def heading(pos: np.ndarray) -> np.ndarray:
    """Heading yaw (rad) of poses ``pos`` (..., 17, 3): the normal of the hip line in the ground
    plane, ``atan2(-h_x, h_y)`` for ``h = left_hip - right_hip`` (0: facing +x)."""
    h = pos[..., _IDX["left_hip"], :] - pos[..., _IDX["right_hip"], :]
    return np.arctan2(-h[..., 0], h[..., 1])


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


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
            np.mean([np.median(_length(pos, f"{s}_{a}", f"{s}_{b}")) for s in ("left", "right")])
        )

    hip_half = float(np.median(_length(pos, "left_hip", "right_hip"))) / 2
    pelvis_hip = float(
        np.mean([np.median(_length(pos, "pelvis", f"{s}_hip")) for s in ("left", "right")])
    )
    sh_half = float(np.median(_length(pos, "left_shoulder", "right_shoulder"))) / 2
    spine_sh = float(
        np.mean([np.median(_length(pos, "spine", f"{s}_shoulder")) for s in ("left", "right")])
    )
    spine_head = float(np.median(_length(pos, "spine", "head")))
    p = pos[frame]
    ankle_z = np.mean([p[_IDX["left_ankle"], 2], p[_IDX["right_ankle"], 2]])
    toe_z = np.mean([p[_IDX["left_toe"], 2], p[_IDX["right_toe"], 2]])
    foot = both("ankle", "toe")
    drop = float(np.clip(ankle_z - toe_z, 0.0, 0.9 * foot))
    head_dir = HEAD_OFFSET / np.linalg.norm(HEAD_OFFSET)
    return AuthoredSkeleton(
        thigh=both("hip", "knee"),
        shank=both("knee", "ankle"),
        ankle_height=float(ankle_z - support_z),
        foot_vec=(float(np.sqrt(foot**2 - drop**2)), 0.0, -drop),
        hip_offset=(0.0, hip_half, -float(np.sqrt(max(pelvis_hip**2 - hip_half**2, 0.0)))),
        spine_offset=(0.0, 0.0, float(np.median(_length(pos, "pelvis", "spine")))),
        shoulder_offset=(0.0, sh_half, float(np.sqrt(max(spine_sh**2 - sh_half**2, 0.0)))),
        head_offset=tuple(float(v) for v in spine_head * head_dir),
        upper_arm=both("shoulder", "elbow"),
        forearm=both("elbow", "hand"),
        stand_pelvis_z=float(p[_IDX["pelvis"], 2] - support_z),
    )


def _two_bone_ik_vec(root, target, l1, l2, pole):
    """:func:`two_bone_ik` with per-frame lengths (T,)."""
    return two_bone_ik(root, target, l1[:, None], l2[:, None], pole)


def blend_poses(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Length-keeping cross-fade of poses ``a`` and ``b`` (T, 17, 3) with weights ``w`` (T,) in
    [0, 1] (0: ``a``, 1: ``b``); see the module docstring for the method."""
    w = np.asarray(w, float)[:, None]
    mix = (1 - w[..., None]) * a + w[..., None] * b
    out = mix.copy()

    def length(p: str, c: str) -> np.ndarray:
        return ((1 - w) * _length(a, p, c)[:, None] + w * _length(b, p, c)[:, None])[:, 0]

    for parent, child in _TRUNK:
        d = mix[:, _IDX[child]] - mix[:, _IDX[parent]]
        d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        out[:, _IDX[child]] = out[:, _IDX[parent]] + length(parent, child)[:, None] * d
    for root, mid, end in _LIMBS:
        pole = mix[:, _IDX[mid]] - out[:, _IDX[root]]
        m, e = _two_bone_ik_vec(
            out[:, _IDX[root]], mix[:, _IDX[end]], length(root, mid), length(mid, end), pole
        )
        out[:, _IDX[mid]], out[:, _IDX[end]] = m, e
    for ankle, toe in _TOES:
        d = mix[:, _IDX[toe]] - mix[:, _IDX[ankle]]
        d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
        out[:, _IDX[toe]] = out[:, _IDX[ankle]] + length(ankle, toe)[:, None] * d
    return out


def _smooth_step(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x**2)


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
    w = _smooth_step(np.arange(n) / (n - 1))
    mid = blend_poses(first.positions[-n:], second.positions[:n], w)
    pos = np.concatenate([first.positions[:-n], mid, second.positions[n:]])
    return HumanMotion(BODY_PARTS, pos, first.fps, {p: p for p in BODY_PARTS}, second.source)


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
    ankles = p0[[_IDX["left_ankle"], _IDX["right_ankle"]]]
    toes = p0[[_IDX["left_toe"], _IDX["right_toe"]]]
    local_xy = (ankles[:, :2] - np.asarray(box.center[:2])) @ box.rotation[:2, :2]
    over = np.all(np.abs(local_xy) < np.asarray(box.half_extents[:2]), axis=1)
    if not np.all(over & (ankles[:, 2] > top) & (ankles[:, 2] < top + 0.15)):
        raise InvalidConfig(
            f"prepend_jump_onto_box: the capture's first frame does not stand on box {box_index} "
            f"(ankles at z = {ankles[:, 2].round(3)} m, box top {top:.3f} m)"
        )
    yaw = float(heading(p0))
    r = _rot_z(yaw)
    centre = ankles[:, :2].mean(axis=0)
    fwd = r[:2, 0]
    depth = _exit_distance(box, centre, -fwd)
    local = (ankles[:, :2] - centre) @ r[:2, :2]  # heading frame (x forward, y left)
    toe_dir = (toes - ankles)[:, :2] @ r[:2, :2]
    feet = tuple(
        (float(local[k, 0]), float(local[k, 1]), float(np.arctan2(toe_dir[k, 1], toe_dir[k, 0])))
        for k in range(2)
    )
    stand = (p0[_IDX["pelvis"], :2] - centre) @ r[:2, :2]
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
    end = jump.positions[-1, _IDX["pelvis"]]
    translation = np.array([*(p0[_IDX["pelvis"], :2] - r[:2, :2] @ end[:2]), 0.0])
    placed = jump.transformed(rotation=r, translation=translation)
    out = splice(placed, cap, blend=blend)
    n_blend = int(round(blend * cap.fps)) + 1
    n_jump = placed.num_frames - n_blend
    feet_idx = [_IDX[p] for p in ("left_ankle", "right_ankle", "left_toe", "right_toe")]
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


def _torso_axes(pos: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` torso frames (columns: forward, left, up) of poses (T, 17, 3): left along the
    shoulder line, up along pelvis -> spine made orthogonal to it."""
    y = pos[:, _IDX["left_shoulder"]] - pos[:, _IDX["right_shoulder"]]
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    z = pos[:, _IDX["spine"]] - pos[:, _IDX["pelvis"]]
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
    sh, el, wr = (_IDX[f"{edit.side}_{j}"] for j in ("shoulder", "elbow", "hand"))
    axes = _torso_axes(pos)
    offsets = (pos[k, [el, wr]] - pos[k, sh]) @ axes[k]  # donor arm in its torso frame
    carried = pos[:, sh, None] + np.einsum("tij,kj->tki", axes, offsets)
    w = np.minimum(
        _smooth_step((t - edit.start) / edit.fade), _smooth_step((edit.end - t) / edit.fade)
    )
    wrist = (1 - w[:, None]) * pos[:, wr] + w[:, None] * carried[:, 1]
    elbow_mix = (1 - w[:, None]) * pos[:, el] + w[:, None] * carried[:, 0]
    l1 = np.linalg.norm(pos[:, el] - pos[:, sh], axis=-1)
    l2 = np.linalg.norm(pos[:, wr] - pos[:, el], axis=-1)
    sel = w > 0
    e, h = _two_bone_ik_vec(
        pos[sel, sh], wrist[sel], l1[sel], l2[sel], elbow_mix[sel] - pos[sel, sh]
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
    sh, el, wr = (m.positions[:, _IDX[f"{side}_{j}"]] for j in ("shoulder", "elbow", "hand"))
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


def edit_capture(
    motion: HumanMotion,
    terrain,
    *,
    clock_start: float = 0.0,
    free_arm_edit: dict | None = None,
    prepend_jump: dict | None = None,
    min_arm_clearance: float = 0.05,
) -> tuple[HumanMotion, dict]:
    """A recipe's edits of a captured motion window, in this order: one arm freed
    (:func:`free_arm`, ``free_arm_edit`` holds :class:`ArmEdit`'s fields with times on the
    capture's clock), then an authored jump prepended (:func:`prepend_jump_onto_box`, with the
    keyword arguments in ``prepend_jump``).

    ``clock_start`` is the capture time of the window's first frame, s. Returns the edited motion
    and a report whose ``motion_parts`` lists, on the output clock, which seconds are authored,
    captured or edited.

    Raises:
        InvalidConfig: an edit that does not fit, or a freed arm that comes closer to the terrain
            than ``min_arm_clearance`` m (it would touch where the capture did not).
    """
    report: dict = {}
    parts: list[dict] = []
    out = to_body_parts(motion)
    shift = 0.0
    arm = None
    if free_arm_edit is not None:
        edit = ArmEdit(**free_arm_edit)
        local = ArmEdit(
            side=edit.side,
            start=edit.start - clock_start,
            end=edit.end - clock_start,
            fade=edit.fade,
            donor=edit.donor - clock_start,
        )
        out = free_arm(out, local)
        lo, hi = (
            int(round(x * out.fps)) for x in (local.start + local.fade, local.end - local.fade)
        )
        clear = float(arm_clearance(out.slice(lo, hi + 1), terrain, local.side).min())
        if clear < min_arm_clearance:
            raise InvalidConfig(
                f"edit_capture: the freed {edit.side} arm comes {clear:.3f} m from the terrain "
                f"(< {min_arm_clearance} m); choose another donor frame (best_donor)"
            )
        arm = (edit, local)
        report["free_arm"] = {**asdict(edit), "min_clearance_m": clear}
    if prepend_jump is not None:
        out, splice_report = prepend_jump_onto_box(out, terrain, **prepend_jump)
        report["prepend_jump"] = asdict(splice_report)
        shift = splice_report.jump_frames / out.fps
        blend = (splice_report.blend_frames - 1) / out.fps
        parts.append({"seconds": [0.0, shift], "origin": "authored, not captured"})
        parts.append({"seconds": [shift, shift + blend], "origin": "cross-fade"})
        start = shift + blend
    else:
        start = 0.0
    end = out.duration
    if arm is not None:
        edit, local = arm
        a, b = local.start + shift, local.end + shift
        parts += [
            {"seconds": [start, a], "origin": "captured"},
            {"seconds": [a, b], "origin": f"captured, {edit.side} arm edited"},
            {"seconds": [b, end], "origin": "captured"},
        ]
    else:
        parts.append({"seconds": [start, end], "origin": "captured"})
    for p in parts:
        p["seconds"] = [round(float(s), 3) for s in p["seconds"]]
    report["motion_parts"] = parts
    return out, report
