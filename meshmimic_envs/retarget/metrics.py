"""Retargeting quality metrics, with OmniRetarget's definitions so figures compare across methods.

All take a G1 ``qpos`` trajectory (T, 36) at ``fps``, the terrain (``sdf(points) -> (dist, grad)``)
and the human's contact labels (T, 4) (:func:`contacts.human_contact_labels`, columns left_foot,
right_foot, left_hand, right_hand), so that any retargeter's output is judged against the same human
contacts.

- penetration: per frame ``depth_t = max(0, -min_i (sdf(p_i) - r_i))`` over the G1 collision
  spheres; reports the max and mean depth (m) and the fraction of frames deeper than 1 cm;
- foot sliding: over steps ``t-1 -> t`` where the human foot is in contact at both frames, the
  robot toe's horizontal speed ``||(p_t - p_{t-1})_xy|| fps``; the fraction of those steps faster
  than 1 cm/s and the mean speed (m/s);
- contact preservation: fraction of the human's (frame, end effector) contacts that the robot
  reproduces: its end effector's collision surface within 2 cm of the terrain (OmniRetarget's test),
  and for a hand also its wrist's horizontal speed below 0.3 m/s (the robot contact labels' speed),
  so that a hand sliding over the surface it should rest on is not counted as kept (feet have
  the sliding metric for that);
- joint-limit violations: fraction of frames with a joint outside its range, and the largest excess
  (rad);
- velocity-limit violations: fraction of frame transitions with ``|dq/dt| > v_max``, and the largest
  ratio;
- seconds per frame of the solve (given by the caller).

A metric with nothing to measure (contact preservation without human contacts, foot sliding without
a foot contact step) is ``None``, and ``not_measured`` names it with the reason: a ratio over no
cases is not a perfect score.
"""

from __future__ import annotations

import numpy as np

from meshmimic_envs.retarget.contacts import (
    end_effector_clearance,
    end_effector_positions,
    horizontal_speed,
)
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.mapping import KEYPOINT_PARTS

PENETRATION_DEPTH = 0.01
"""Frames deeper than this count as penetrating, m."""
SLIDING_SPEED = 0.01
"""A contact foot faster than this slides, m/s."""
CONTACT_DISTANCE = 0.02
"""A human contact is preserved when the robot's end effector is this close to the terrain, m."""
HAND_CONTACT_SPEED = 0.3
"""... and, for a hand, when its wrist's horizontal speed is below this, m/s
(``RetargetCfg.contact_speed``)."""


def penetration_depth(qpos: np.ndarray, terrain, kin: G1Kinematics | None = None) -> np.ndarray:
    """``(T,)`` deepest penetration of any G1 collision sphere per frame, m (0 when clear)."""
    kin = kin or G1Kinematics()
    pts = kin.collision_points_trajectory(qpos)
    dist, _ = terrain.sdf(pts.reshape(-1, 3))
    clear = np.asarray(dist).reshape(pts.shape[:2]) - kin.point_radius[None]
    return np.maximum(0.0, -clear.min(axis=1))


def toe_positions(qpos: np.ndarray, kin: G1Kinematics | None = None) -> np.ndarray:
    """``(T, 2, 3)`` world positions of the left and right toe keypoints, m."""
    kin = kin or G1Kinematics()
    kp = kin.keypoints_trajectory(qpos)
    return kp[:, [KEYPOINT_PARTS.index("left_toe"), KEYPOINT_PARTS.index("right_toe")]]


def retarget_metrics(
    qpos: np.ndarray,
    fps: float,
    terrain,
    human_contacts: np.ndarray,
    *,
    seconds_per_frame: float | None = None,
    kin: G1Kinematics | None = None,
) -> dict:
    """The metrics of the module docstring as a JSON-ready dict (lengths in m, speeds in m/s)."""
    kin = kin or G1Kinematics()
    qpos = np.asarray(qpos, dtype=float)
    hc = np.asarray(human_contacts, dtype=bool)
    if hc.shape != (len(qpos), 4):
        from meshmimic_envs.errors import InvalidMotion

        raise InvalidMotion(f"human_contacts has shape {hc.shape}, expected ({len(qpos)}, 4)")
    depth = penetration_depth(qpos, terrain, kin)
    toe = toe_positions(qpos, kin)  # (T, 2, 3)
    # speed over each step t-1 -> t whose both frames the human foot is in contact: a touchdown or
    # lift-off step is not sliding
    toe_speed = np.linalg.norm(np.diff(toe[..., :2], axis=0), axis=-1) * fps  # (T-1, 2)
    foot_c = hc[1:, :2] & hc[:-1, :2]
    speeds = toe_speed[foot_c]
    clear = end_effector_clearance(qpos, terrain, kin)  # (T, 4)
    reproduced = clear < CONTACT_DISTANCE  # (T, 4)
    hand_speed = horizontal_speed(end_effector_positions(qpos, kin)[:, 2:], fps)  # (T, 2)
    reproduced[:, 2:] &= hand_speed < HAND_CONTACT_SPEED
    kept = reproduced[hc]
    lim = kin.joint_limits
    qj = qpos[:, 7:]
    excess = np.maximum(lim[:, 0] - qj, qj - lim[:, 1]).max(axis=1)
    vel = np.abs(np.diff(qj, axis=0)) * fps
    vel_ratio = (vel / kin.velocity_limits).max(axis=1) if len(vel) else np.zeros(0)
    feet, hands = hc[:, :2], hc[:, 2:]
    not_measured = {}
    if not hc.any():
        not_measured["contact_preservation"] = "the human motion has no contacts to preserve"
    if not feet.any():
        not_measured["contact_preservation_feet"] = "the human feet touch nothing"
    if not hands.any():
        not_measured["contact_preservation_hands"] = "the human hands touch nothing"
    if not len(speeds):
        not_measured["foot_sliding"] = "no step with a human foot in contact at both frames"
    return {
        "frames": int(len(qpos)),
        "fps": float(fps),
        "penetration_max_m": float(depth.max()),
        "penetration_mean_m": float(depth.mean()),
        "penetration_frames_over_1cm": float(np.mean(depth > PENETRATION_DEPTH)),
        "foot_contact_steps": int(foot_c.sum()),
        "foot_sliding_fraction": float(np.mean(speeds > SLIDING_SPEED)) if len(speeds) else None,
        "foot_sliding_mean_speed_mps": float(speeds.mean()) if len(speeds) else None,
        "human_contacts": int(hc.sum()),
        "contact_preservation": float(kept.mean()) if len(kept) else None,
        "contact_preservation_feet": float(np.mean(reproduced[:, :2][feet]))
        if feet.any()
        else None,
        "contact_preservation_hands": float(np.mean(reproduced[:, 2:][hands]))
        if hands.any()
        else None,
        "joint_limit_violation_frames": float(np.mean(excess > 1e-6)),
        "joint_limit_violation_max_rad": float(max(excess.max(), 0.0)),
        "velocity_limit_violation_frames": float(np.mean(vel_ratio > 1.0))
        if len(vel_ratio)
        else 0.0,
        "velocity_limit_max_ratio": float(vel_ratio.max()) if len(vel_ratio) else 0.0,
        "seconds_per_frame": None if seconds_per_frame is None else float(seconds_per_frame),
        "not_measured": not_measured,
    }


# ---------------------------------------------------------------------------------------------
# Robot-side stance: what the physics will see, in the scene's own MuJoCo model
# ---------------------------------------------------------------------------------------------

STANCE_DISTANCE = 0.005
"""A robot foot is in stance when one of its collision geoms is this close to the terrain, m."""
STANCE_FAST_SPEED = 0.05
"""A stance step whose contact point moves faster than this counts as fast, m/s."""


def scene_model(terrain, *, collision_dir=None):
    """The env's MuJoCo model of ``terrain`` with the G1 (:func:`terrain.mjcf.compose_scene`:
    floor, terrain geoms, the robot under ``robot/``), compiled."""
    from meshmimic_envs.terrain.mjcf import compose_scene

    return compose_scene(terrain, collision_dir=collision_dir).compile()


def _geom_groups(model) -> tuple[list[int], list[list[int]], list[int]]:
    """(terrain geoms, [left foot geoms, right foot geoms], every robot collision geom) of a model
    with one free-floating robot: collision geoms (contype or conaffinity set) on static bodies
    are terrain, those under the robot's root are the robot's, and a foot's are those on bodies
    named ``*left_ankle_roll*`` / ``*right_ankle_roll*`` (the G1's, ours or holosoma's)."""
    import mujoco

    collide = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    robot_root = model.body_rootid[model.jnt_bodyid[free[0]]] if free else -1
    terrain, robot, feet = [], [], [[], []]
    for g in np.flatnonzero(collide):
        body = int(model.geom_bodyid[g])
        if model.body_rootid[body] != robot_root:
            if model.body_dofnum[body] == 0 and (body == 0 or model.body_weldid[body] == 0):
                terrain.append(int(g))
            continue
        robot.append(int(g))
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or ""
        for e, side in enumerate(("left", "right")):
            if f"{side}_ankle_roll" in name.rsplit("/", 1)[-1]:
                feet[e].append(int(g))
    if not terrain or not all(feet):
        from meshmimic_envs.errors import InvalidConfig

        raise InvalidConfig(
            "the stance measure needs a model with static terrain geoms and a free-floating G1 "
            "with collision geoms on its left_ankle_roll_link and right_ankle_roll_link; found "
            f"{len(terrain)} terrain geoms and {len(feet[0])} / {len(feet[1])} foot geoms"
        )
    return terrain, feet, robot


def robot_stance(qpos: np.ndarray, fps: float, model) -> dict[str, np.ndarray]:
    """Replay ``qpos`` (T, 36: root xyz, root quat wxyz, 29 joints) in ``model`` (the scene's env
    model, :func:`scene_model`) and measure what its collision geometry does on the terrain.

    Per frame and foot: the clearance ``c = min_{g in foot, h in terrain} d(g, h)`` (MuJoCo's
    signed geom distance, ``mj_geomDistance``; negative when penetrating) and the foot's nearest
    point on its geoms. A foot is in stance when ``c <= STANCE_DISTANCE``. Over each step
    ``t-1 -> t`` in stance at both frames, the stance speed is the horizontal speed of the foot's
    material point nearest the terrain at ``t`` (fixed in the foot body), ``||(p_t - p_{t-1})_xy||
    fps``: the slip the physics would have to produce. Penetration per frame: the deepest
    ``-d(g, h)`` over every robot collision geom and terrain geom (0 when clear).

    Returns ``clearance (T, 2)``, ``stance (T, 2)`` bool, ``step_speed (T-1, 2)`` (NaN where not a
    stance step), ``penetration (T,)``, all in m and m/s.
    """
    import mujoco

    qpos = np.asarray(qpos, dtype=float)
    terrain, feet, robot = _geom_groups(model)
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    adr = int(model.jnt_qposadr[free[0]])
    data = mujoco.MjData(model)
    num = len(qpos)
    fromto = np.zeros(6)
    clearance = np.full((num, 2), np.inf)
    point_b = np.zeros((num, 2, 3))  # nearest point in the foot body frame
    body_pos = np.zeros((num, 2, 3))
    body_rot = np.zeros((num, 2, 3, 3))
    depth = np.zeros(num)
    foot_set = {g for f in feet for g in f}
    probe = 0.05  # distances beyond this are not needed exactly
    for t in range(num):
        data.qpos[adr : adr + qpos.shape[1]] = qpos[t]
        mujoco.mj_kinematics(model, data)
        deepest = 0.0
        for g in robot:
            if g in foot_set:
                continue
            for h in terrain:
                d = mujoco.mj_geomDistance(model, data, g, h, 0.0, None)
                deepest = min(deepest, d)
        for e, geoms in enumerate(feet):
            body = model.geom_bodyid[geoms[0]]
            pos, rot = data.xpos[body].copy(), data.xmat[body].reshape(3, 3).copy()
            body_pos[t, e], body_rot[t, e] = pos, rot
            for g in geoms:
                for h in terrain:
                    d = mujoco.mj_geomDistance(model, data, g, h, probe, fromto)
                    if d < clearance[t, e]:
                        clearance[t, e] = d
                        point_b[t, e] = rot.T @ (fromto[:3] - pos)
            deepest = min(deepest, clearance[t, e])
        depth[t] = max(0.0, -deepest)
    stance = clearance <= STANCE_DISTANCE
    step_speed = np.full((max(num - 1, 0), 2), np.nan)
    for e in range(2):
        for t in np.flatnonzero(stance[1:, e] & stance[:-1, e]) + 1:
            now = body_pos[t, e] + body_rot[t, e] @ point_b[t, e]
            before = body_pos[t - 1, e] + body_rot[t - 1, e] @ point_b[t, e]
            step_speed[t - 1, e] = np.linalg.norm((now - before)[:2]) * fps
    return {
        "clearance": clearance,
        "stance": stance,
        "step_speed": step_speed,
        "penetration": depth,
    }


def stance_metrics(qpos: np.ndarray, fps: float, model, *, rep: dict | None = None) -> dict:
    """The robot-side stance measure of :func:`robot_stance` (``rep``, computed when not given)
    as a JSON-ready dict: ``stance_steps``, ``stance_speed_mean_cm_s`` (mean stance foot speed),
    ``stance_fast_fraction`` (share of stance steps faster than ``STANCE_FAST_SPEED``),
    ``stance_speed_max_cm_s``, ``stance_frames_fraction`` (per foot), ``no_foot_near_fraction``
    (share of frames with both feet more than ``HOVER_DISTANCE`` from the terrain: flight, a
    hang, or a clip that floats) and ``penetration_max_cm`` in ``model``; ``None`` with a
    ``not_measured`` reason when no step is a stance step."""
    rep = rep if rep is not None else robot_stance(qpos, fps, model)
    speeds = rep["step_speed"][np.isfinite(rep["step_speed"])]
    out = {
        "stance_distance_m": STANCE_DISTANCE,
        "stance_steps": int(len(speeds)),
        "stance_frames_fraction": np.round(rep["stance"].mean(axis=0), 4).tolist(),
        "stance_speed_mean_cm_s": float(speeds.mean() * 100) if len(speeds) else None,
        "stance_fast_fraction": float(np.mean(speeds > STANCE_FAST_SPEED)) if len(speeds) else None,
        "stance_speed_max_cm_s": float(speeds.max() * 100) if len(speeds) else None,
        "no_foot_near_fraction": float(np.mean((rep["clearance"] > HOVER_DISTANCE).all(axis=1)))
        if len(qpos)
        else 0.0,
        "penetration_max_cm": float(rep["penetration"].max() * 100) if len(qpos) else 0.0,
        "not_measured": {},
    }
    if not len(speeds):
        out["not_measured"]["stance_speed"] = (
            f"no step has a robot foot within {STANCE_DISTANCE * 1000:.0f} mm of the terrain at "
            "both frames"
        )
    return out


STILL_SPEED = 0.1
"""A human foot is still when its toe's 3-D speed is below this, m/s."""
STILL_SECONDS = 0.5
"""Still feet for at least this long make a motion one where the human obviously stands, s."""
STANDING_TOE_HEIGHT = 0.15
"""A still human toe this close to the terrain (before any sole offset: the largest offset the
estimate allows, ``contacts.MAX_SOLE_OFFSET``) is a standing foot, m."""
HOVER_DISTANCE = 0.02
"""A robot foot whose collision geometry is farther than this from the terrain while the human
foot stands hovers, m (a G1 foot standing flat is at 0; the env drops it on reset)."""
HOVER_FRACTION = 0.10
"""A clip whose robot feet hover on more than this share of the human's standing foot-frames is
reported loudly (:func:`contact_warnings`)."""


def human_standing(keypoints: np.ndarray, fps: float, terrain) -> np.ndarray:
    """``(T, 2)`` bool: the human foot stands: its toe still (3-D speed < ``STILL_SPEED``) and
    within ``STANDING_TOE_HEIGHT`` of ``terrain`` (the terrain the human moved on). Fixed
    thresholds, independent of the retargeter's settings, so that it judges them."""
    toe_idx = [KEYPOINT_PARTS.index("left_toe"), KEYPOINT_PARTS.index("right_toe")]
    toes = np.asarray(keypoints)[:, toe_idx]  # (T, 2, 3)
    if len(toes) < 2:
        return np.zeros((len(toes), 2), dtype=bool)
    speed = np.linalg.norm(np.gradient(toes, 1.0 / fps, axis=0), axis=-1)
    height = np.asarray(terrain.sdf(toes.reshape(-1, 3))[0]).reshape(-1, 2)
    return (speed < STILL_SPEED) & (height < STANDING_TOE_HEIGHT)


def standing_metrics(clearance: np.ndarray, standing: np.ndarray, fps: float) -> dict:
    """Does the robot foot rest on the terrain where the human stands? ``clearance`` (T, 2) the
    robot feet's distance to the terrain in their env model (:func:`robot_stance`, capped at its
    5 cm probe), ``standing`` (T, 2) :func:`human_standing` at the same frames.

    Reported: ``standing_foot_frames``, ``hover_fraction`` (share of them with the robot foot
    more than ``HOVER_DISTANCE`` up), ``sole_height_median_cm`` / ``sole_height_p90_cm`` (robot
    foot clearance over them), ``hover_longest_s`` (longest run of frames with a hovering
    standing foot) and ``hover_frames`` (first and last such frame); ``hover_fraction`` is
    ``None`` when the human never stands."""
    clearance = np.asarray(clearance, dtype=float)
    standing = np.asarray(standing, dtype=bool)
    on = clearance[standing]
    hover = standing & (clearance > HOVER_DISTANCE)
    frames = np.flatnonzero(hover.any(axis=1))
    longest, run = 0, 0
    for h in hover.any(axis=1):
        run = run + 1 if h else 0
        longest = max(longest, run)
    return {
        "hover_distance_m": HOVER_DISTANCE,
        "standing_foot_frames": int(standing.sum()),
        "hover_fraction": float(np.mean(on > HOVER_DISTANCE)) if len(on) else None,
        "sole_height_median_cm": float(np.median(on) * 100) if len(on) else None,
        "sole_height_p90_cm": float(np.percentile(on, 90) * 100) if len(on) else None,
        "hover_longest_s": round(longest / fps, 3),
        "hover_frames": [int(frames[0]), int(frames[-1])] if len(frames) else None,
    }


def contact_warnings(
    human_keypoints: np.ndarray, fps: float, human_contacts: np.ndarray, metrics: dict
) -> list[str]:
    """Warnings for a run whose human obviously stands (a toe still for ``STILL_SECONDS`` or more)
    but whose feet labels or robot feet say nothing touches: the perfect-looking metrics of such a
    run measure nothing. ``metrics`` is the run's :func:`retarget_metrics` dict with
    ``robot_stance`` (:func:`stance_metrics`)."""
    toe_idx = [KEYPOINT_PARTS.index("left_toe"), KEYPOINT_PARTS.index("right_toe")]
    toes = np.asarray(human_keypoints)[:, toe_idx]
    if len(toes) < 2:
        return []
    speed = np.linalg.norm(np.gradient(toes, 1.0 / fps, axis=0), axis=-1)  # (T, 2)
    still = speed < STILL_SPEED
    still_s = still.any(axis=1).sum() / fps
    out = []
    if still_s < STILL_SECONDS:
        return out
    hc = np.asarray(human_contacts, dtype=bool)[:, :2]
    labelled = float((hc & still).sum() / max(still.sum(), 1))
    if labelled < 0.2:
        out.append(
            f"the human's feet are still for {still_s:.1f} s but only {labelled:.0%} of those "
            f"foot-frames are labelled contacts ({int(hc.sum())} foot contacts in all): the human "
            "stands above or below the terrain (its feet do not reach it, or the terrain is "
            "misplaced); contact and sliding metrics measure nothing here (set "
            "RetargetCfg.sole_offset, or check the terrain)"
        )
    stance = metrics.get("robot_stance") or {}
    standing = metrics.get("standing") or {}
    if (standing.get("hover_fraction") or 0.0) > HOVER_FRACTION:
        first, last = standing["hover_frames"]
        out.append(
            f"the robot's feet hover more than {HOVER_DISTANCE * 100:.0f} cm above the terrain "
            f"on {standing['hover_fraction']:.0%} of the {standing['standing_foot_frames']} "
            f"foot-frames where the human foot stands (median sole height "
            f"{standing['sole_height_median_cm']:.1f} cm, frames {first}-{last}, longest "
            f"{standing['hover_longest_s']:.2f} s): the clip floats there, a robot started in it "
            "drops (check the sole offset and the contact labels)"
        )
    if stance.get("stance_steps", 1) == 0:
        out.append(
            f"the robot's feet never come within {STANCE_DISTANCE * 1000:.0f} mm of the terrain "
            f"although the human's feet are still for {still_s:.1f} s: the clip floats"
        )
    return out
