"""``retarget(motion, terrain, cfg) -> Clip``: contact-preserving interaction-mesh retargeting.

Method (MeshMimic, after OmniRetarget):

1. resample the human to ``cfg.solve_fps`` and scale it by the height ratio (:mod:`mapping`);
2. label the human's foot and hand contacts with the terrain (:mod:`contacts`; hand speeds from the
   unscaled motion);
3. per frame, build the interaction mesh of the scaled keypoints and nearby + far terrain samples
   (:mod:`interaction_mesh`) and run the SQP of :mod:`sqp` (Laplacian energy, hard joint-position,
   joint-velocity, non-penetration, stance-foot and supporting-hand anchoring constraints, trust
   region), warm-started
   from the previous frame: ``cfg.first_frame_iters`` iterations on the first frame,
   ``cfg.iters_per_frame`` after (:mod:`trajectory`; which feet are held: :mod:`stance`);
4. correct residual terrain penetration along the SDF gradient (:mod:`penetration`);
5. label the robot's contacts, build the clip by MuJoCo forward kinematics and resample it to
   ``cfg.clip_fps`` (what the run produced: :mod:`result`; input checks: :mod:`inputs`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.clips.kinematics import clip_from_qpos
from meshmimic_envs.clips.resample import resample_qpos
from meshmimic_envs.human import HumanMotion
from meshmimic_envs.retarget.config import RetargetCfg
from meshmimic_envs.retarget.contacts import (
    estimate_sole_offset,
    horizontal_speed,
    human_contact_labels,
    robot_contact_labels,
)
from meshmimic_envs.retarget.inputs import check_motion, check_terrain, to_solve_rate
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.mapping import (
    HAND_PARTS,
    KEYPOINT_PARTS,
    height_ratio,
    human_keypoints,
    scale_keypoints,
)
from meshmimic_envs.retarget.metrics import human_standing
from meshmimic_envs.retarget.penetration import correct_penetration
from meshmimic_envs.retarget.result import RetargetResult
from meshmimic_envs.retarget.stance import robot_stance_window
from meshmimic_envs.retarget.trajectory import correction_sdf, initial_qpos, solve_trajectory

__all__ = [  # the pieces moved into modules of their own stay importable from here
    "RetargetResult",
    "check_motion",
    "check_terrain",
    "correction_sdf",
    "initial_qpos",
    "retarget",
    "retarget_detailed",
    "robot_stance_window",
    "solve_trajectory",
    "to_solve_rate",
]


def retarget_detailed(
    motion: HumanMotion,
    terrain,
    cfg: RetargetCfg | None = None,
    *,
    frames: tuple[int, int | None] | None = None,
    human_terrain=None,
    deform_points: Callable[[np.ndarray], np.ndarray] | None = None,
) -> RetargetResult:
    """:func:`retarget`, returning the :class:`RetargetResult` (qpos at the solve rate, contacts,
    timing).

    ``frames = (start, stop)`` selects frames of the motion *at the solve rate*.
    """
    cfg = cfg or RetargetCfg()
    check_motion(motion)
    check_terrain(terrain)
    motion = to_solve_rate(motion, cfg.solve_fps)
    if frames is not None:
        motion = motion.slice(frames[0], frames[1])
    raw = human_keypoints(motion)
    scale = (
        cfg.human_scale if cfg.human_scale is not None else height_ratio(motion, cfg.robot_height)
    )
    keypoints = scale_keypoints(
        raw, scale, cfg.scale_about, human_terrain if human_terrain is not None else terrain
    )
    fps = motion.fps
    # a planted hand is still in the human's own motion, not always in the scaled one (the scaling
    # centre moves to the hand and back): the hand labels take the unscaled speed times the scale
    hands = [KEYPOINT_PARTS.index(p) for p in HAND_PARTS]
    hand_speed = scale * horizontal_speed(raw[:, hands], fps)  # (T, 2) m/s
    labelled_on = human_terrain if human_terrain is not None else terrain
    sole_offset, sole_report = estimate_sole_offset(keypoints, fps, labelled_on, cfg)
    contacts_h = human_contact_labels(
        keypoints,
        fps,
        labelled_on,
        cfg,
        hand_speed=hand_speed,
        sole_offset=sole_offset,
    )
    window = robot_stance_window(keypoints, fps, labelled_on, cfg, sole_offset, contacts_h)
    stance = np.zeros((len(keypoints), 2), dtype=bool)
    kin = G1Kinematics()
    start = time.perf_counter()
    qpos, offsets = solve_trajectory(
        keypoints,
        fps,
        terrain,
        cfg,
        human_contacts=contacts_h,
        stance_window=window,
        human_terrain=human_terrain,
        deform_points=deform_points,
        kin=kin,
        stance_out=stance,
    )
    spf = (time.perf_counter() - start) / len(qpos)
    contacts_r = robot_contact_labels(qpos, fps, terrain, cfg, kin)
    source = (
        f"meshmimic retarget (interaction mesh + SQP, scale {scale:.4f}) of "
        f"{motion.source or 'a human motion'}"
    )
    if abs(cfg.clip_fps - fps) > 1e-9:
        # Interpolated frames can dip into the terrain where the solved ones do not (a foot passing
        # a box edge): the correction runs again at the clip rate, on what is shipped.
        qpos_clip = resample_qpos(qpos, fps, cfg.clip_fps)
        if cfg.penetration_correction:
            qpos_clip, _ = correct_penetration(
                qpos_clip,
                correction_sdf(terrain, qpos_clip, cfg, kin),
                tolerance=cfg.penetration_tolerance,
                near=cfg.penetration_near,
                sigma=cfg.penetration_smoothing * cfg.clip_fps / fps,
                kin=kin,
                capsules=cfg.capsule_closest_points,
            )
        contacts_clip = robot_contact_labels(qpos_clip, cfg.clip_fps, terrain, cfg, kin)
    else:
        qpos_clip, contacts_clip = qpos, contacts_r
    clip = clip_from_qpos(
        qpos_clip,
        cfg.clip_fps,
        contacts=contacts_clip,
        terrain_id=getattr(terrain, "name", ""),
        source=source,
    )
    return RetargetResult(
        clip=clip,
        qpos=qpos,
        fps=fps,
        human_keypoints=keypoints,
        human_contacts=contacts_h,
        robot_contacts=contacts_r,
        root_offsets=offsets,
        scale=scale,
        seconds_per_frame=spf,
        stance=stance,
        sole_offset=sole_offset,
        report={"sole_offset": sole_report},
        human_standing=human_standing(keypoints, fps, labelled_on),
    )


def retarget(motion: HumanMotion, terrain, cfg: RetargetCfg | None = None) -> Clip:
    """Retarget a human motion onto the G1 on ``terrain`` (see the module docstring for the method).

    Args:
        motion: joint positions (world, z up, m) with every body part of
        :data:`mapping.KEYPOINT_PARTS`. terrain: a :class:`meshmimic_envs.terrain.Terrain` (``sdf``,
        ``surface_points``). cfg: settings (default :class:`RetargetCfg`).

    Returns:
        The G1 :class:`Clip` at ``cfg.clip_fps`` with contact labels (left/right foot, left/right
        hand).

    Raises:
        InvalidMotion: not a HumanMotion or non-finite positions. NameNotFound: a body part the
        retargeter needs is not mapped. InvalidTerrain: no terrain. RetargetFailed: a per-frame QP
        is infeasible (names the frame and active constraints).
    """
    return retarget_detailed(motion, terrain, cfg).clip
