"""Authoring a motion from a contact plan: end-effector targets, IK, checks.

:func:`author_from_plan` samples the pelvis path and the keyframed torso angles, places the feet
and hands (:func:`~meshmimic_envs.motions.trajectory.foot_targets`,
:func:`~meshmimic_envs.motions.trajectory.hand_targets`), solves each limb by analytic two-bone IK
(:func:`~meshmimic_envs.motions.ik.two_bone_ik`) on an :class:`AuthoredSkeleton` and checks that
every contact is reached. :func:`author_clearing` raises the swing into the landing until no body
proxy point enters a box (:func:`box_penetration`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion
from meshmimic_envs.human.surface import SURFACE_BONES, body_surface_points
from meshmimic_envs.motions.ik import rot_x, rot_y, rot_z, two_bone_ik
from meshmimic_envs.motions.plan import EFFECTORS, AuthoredMotion, ContactPlan
from meshmimic_envs.motions.skeleton import DEFAULT_SKELETON, HAND_RADIUS, AuthoredSkeleton
from meshmimic_envs.motions.trajectory import (
    PelvisTrajectory,
    foot_targets,
    hand_targets,
    keyframes,
)

AUTHORED_FPS = 120.0
"""Frame rate of authored motions, Hz."""


@dataclass
class PoseTargets:
    """Everything the IK needs, per frame."""

    times: np.ndarray  # (T,)
    pelvis: np.ndarray  # (T, 3)
    yaw: np.ndarray  # (T,)
    pitch: np.ndarray  # (T,) pelvis forward lean, rad
    roll: np.ndarray  # (T,) pelvis roll, rad (> 0 leans right)
    chest_pitch: np.ndarray  # (T,) extra lean of the chest over the pelvis
    ankles: dict[str, np.ndarray]  # side -> (T, 3)
    foot_pitch: dict[str, np.ndarray]  # side -> (T,) heel-up angle, rad
    foot_yaw: dict[str, np.ndarray]
    hands: dict[str, np.ndarray]  # side -> (T, 3) wrist targets, world


def solve_pose(
    tg: PoseTargets, sk: AuthoredSkeleton = DEFAULT_SKELETON
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Joint positions ``(T, 17, 3)`` in BODY_PARTS order, and per-effector target misses (T,) m."""
    r_pelvis = rot_z(tg.yaw) @ rot_y(tg.pitch) @ rot_x(tg.roll)
    r_chest = r_pelvis @ rot_y(tg.chest_pitch)
    fwd = np.stack([np.cos(tg.yaw), np.sin(tg.yaw), np.zeros_like(tg.yaw)], -1)
    left = np.stack([-np.sin(tg.yaw), np.cos(tg.yaw), np.zeros_like(tg.yaw)], -1)
    up = np.array([0.0, 0.0, 1.0])
    j = {"pelvis": tg.pelvis}
    j["spine"] = tg.pelvis + r_pelvis @ np.asarray(sk.spine_offset)
    j["head"] = j["spine"] + r_chest @ np.asarray(sk.head_offset)
    miss = {}
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        flip = np.array([1.0, sgn, 1.0])
        j[f"{side}_hip"] = tg.pelvis + r_pelvis @ (np.asarray(sk.hip_offset) * flip)
        # Pole vectors turn with the limb in the sagittal plane: for a unit hip -> ankle direction
        # u = a fwd + b up the knee points along -b fwd + a up (forward when the foot is below,
        # up when it is in front, down when it is behind); elbows point the opposite way.
        u = tg.ankles[side] - j[f"{side}_hip"]
        u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-9)
        a, b = np.sum(u * fwd, -1, keepdims=True), u[:, 2:3]
        knee_pole = -b * fwd + a * up + 0.1 * sgn * left
        knee, ankle = two_bone_ik(j[f"{side}_hip"], tg.ankles[side], sk.thigh, sk.shank, knee_pole)
        j[f"{side}_knee"], j[f"{side}_ankle"] = knee, ankle
        r_foot = rot_z(tg.foot_yaw[side]) @ rot_y(tg.foot_pitch[side])
        j[f"{side}_toe"] = ankle + r_foot @ np.asarray(sk.foot_vec)
        miss[f"{side}_foot"] = np.linalg.norm(ankle - tg.ankles[side], axis=-1)
        j[f"{side}_shoulder"] = j["spine"] + r_chest @ (np.asarray(sk.shoulder_offset) * flip)
        u = tg.hands[side] - j[f"{side}_shoulder"]
        u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-9)
        a, b = np.sum(u * fwd, -1, keepdims=True), u[:, 2:3]
        pole = b * fwd - a * up + 0.4 * sgn * left
        elbow, wrist = two_bone_ik(
            j[f"{side}_shoulder"], tg.hands[side], sk.upper_arm, sk.forearm, pole
        )
        j[f"{side}_elbow"], j[f"{side}_hand"] = elbow, wrist
        miss[f"{side}_hand"] = np.linalg.norm(wrist - tg.hands[side], axis=-1)
    return np.stack([j[p] for p in BODY_PARTS], axis=1), miss


def author_from_plan(
    plan: ContactPlan,
    pelvis: PelvisTrajectory,
    *,
    yaw_keys,
    pitch_keys,
    roll_keys,
    chest_keys,
    hand_keys: dict[str, Sequence[tuple[float, object]]],
    fps: float,
    source: str,
    max_miss: float = 0.002,
    skeleton: AuthoredSkeleton = DEFAULT_SKELETON,
) -> AuthoredMotion:
    """The motion of ``plan``: the pelvis on ``pelvis``, torso angles (rad) and free hands (m,
    relative to the shoulder in the heading frame) keyed by ``(t, value)`` pairs, solved at
    ``fps`` Hz on ``skeleton``.

    Raises:
        InvalidConfig: an effector misses a contact point by more than ``max_miss`` m.
    """
    n = int(round(plan.duration * fps)) + 1
    times = np.arange(n) / fps
    ankles, fpitch, fyaw, hands = {}, {}, {}, {}
    p = pelvis(times)
    yaw = keyframes(times, yaw_keys)
    for side in ("left", "right"):
        ankles[side], fpitch[side], fyaw[side] = foot_targets(plan, side, times, pelvis, skeleton)
    fwd = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], -1)
    left = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], -1)
    tg = PoseTargets(
        times,
        p,
        yaw,
        keyframes(times, pitch_keys),
        keyframes(times, roll_keys),
        keyframes(times, chest_keys),
        ankles,
        fpitch,
        fyaw,
        hands,
    )
    # Free hands are keyed relative to the shoulder in the heading frame (fwd, left, up).
    pos0, _ = solve_pose(PoseTargets(**{**tg.__dict__, "hands": {"left": p, "right": p}}), skeleton)
    for side in ("left", "right"):
        shoulder = pos0[:, BODY_PARTS.index(f"{side}_shoulder")]
        keys = list(hand_keys[side])
        for c in plan.contacts_of(f"{side}_hand"):
            # Key the free hand at the contact point at its ends, so it arrives and leaves smoothly.
            keys = [k for k in keys if not c.start - 0.1 <= k[0] <= c.end + 0.1]
            for t_c in (c.start, c.end):
                f = int(np.clip(round(t_c * fps), 0, n - 1))
                d = np.asarray(c.position) + [0.0, 0.0, HAND_RADIUS] - shoulder[f]
                keys.append((t_c, (d @ fwd[f], d @ left[f], d[2])))
        rel = keyframes(times, sorted(keys, key=lambda k: k[0]))
        free = (
            shoulder + rel[:, :1] * fwd + rel[:, 1:2] * left + rel[:, 2:3] * np.array([0, 0, 1.0])
        )
        hands[side] = hand_targets(plan, side, times, free)
    positions, miss = solve_pose(tg, skeleton)
    mask = plan.contact_mask(times)
    for k, eff in enumerate(EFFECTORS):
        worst = float(miss[eff][mask[:, k]].max(initial=0.0))
        if worst > max_miss:
            t_bad = times[mask[:, k]][int(np.argmax(miss[eff][mask[:, k]]))]
            raise InvalidConfig(
                f"authored {plan.name}: the {eff} cannot reach its contact point "
                f"(misses it by {worst * 100:.1f} cm at t = {t_bad:.3f} s): change the "
                "plan's positions or the pelvis path"
            )
    motion = HumanMotion(BODY_PARTS, positions, fps, {p_: p_ for p_ in BODY_PARTS}, source=source)
    return AuthoredMotion(motion, plan)


def box_penetration(motion: HumanMotion, plan: ContactPlan, margin: float = 0.005) -> float:
    """Deepest penetration (m, >= 0) of body proxy points into the plan's boxes.

    Points count from ``margin`` outside the box (feet: from its faces, as they land on it). Hands
    may touch, and so may the feet and the supporting forearm while the plan has them in contact.
    """
    pts, _, ids = body_surface_points(motion, None, 24)
    times = np.arange(motion.num_frames) / motion.fps
    mask = plan.contact_mask(times)
    skip = np.zeros((len(times), len(ids)), dtype=bool)
    for k, eff in enumerate(EFFECTORS):
        bone = np.isin(ids, [SURFACE_BONES.index(eff)])
        skip |= (mask[:, k, None] | eff.endswith("hand")) & bone[None]
        if eff.endswith("hand"):  # the forearm ends in the wrist resting on (or nearing) the top
            near = mask[:, k] | plan.contact_mask(times + 0.15)[:, k]
            near |= plan.contact_mask(times - 0.15)[:, k]
            forearm = SURFACE_BONES.index(eff.replace("hand", "forearm"))
            skip |= near[:, None] & (ids == forearm)[None]
    feet = np.isin(ids, [SURFACE_BONES.index("left_foot"), SURFACE_BONES.index("right_foot")])
    depth = 0.0
    for box in plan.boxes:
        lo, hi = np.asarray(box.min_corner), np.asarray(box.max_corner)
        margins = np.where(feet, 0.0, margin)[None]
        inside = np.min(np.minimum(pts - lo, hi - pts), axis=-1) + margins  # > 0 inside
        inside[skip] = -1.0
        depth = max(depth, float(inside.max(initial=-1.0)))
    return max(depth, 0.0)


def authored_source(name: str, module: str, params: dict) -> str:
    """The ``source`` of an authored motion: "authored, not captured", what, where, with what."""
    args = ", ".join(f"{k}={v}" for k, v in params.items())
    return f"authored, not captured: {name} from a contact plan ({module}; {args})"


def author_clearing(
    plan_with: Callable[[float], ContactPlan],
    swings: np.ndarray,
    pelvis: PelvisTrajectory,
    *,
    what: str,
    **build: object,
) -> AuthoredMotion:
    """The first of ``plan_with(swing)`` over ``swings`` (landing swing heights, m, ascending)
    whose authored motion (:func:`author_from_plan` with ``build``) enters none of the plan's
    boxes (:func:`box_penetration` is 0).

    Raises:
        InvalidConfig: no swing height clears the boxes (``what`` says which motion and why).
    """
    for swing in swings:
        plan = plan_with(float(swing))
        out = author_from_plan(plan, pelvis, **build)
        if box_penetration(out.motion, plan) == 0.0:
            return out
    raise InvalidConfig(what)
