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
   ``cfg.iters_per_frame`` after;
4. correct residual terrain penetration along the SDF gradient (:mod:`penetration`);
5. label the robot's contacts, build the clip by MuJoCo forward kinematics and resample it to
   ``cfg.clip_fps``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.errors import InvalidMotion, InvalidTerrain
from meshmimic_envs.human import HumanMotion
from meshmimic_envs.retarget.config import RetargetCfg
from meshmimic_envs.retarget.contacts import (
    estimate_sole_offset,
    horizontal_speed,
    human_contact_labels,
    robot_contact_labels,
)
from meshmimic_envs.retarget.interaction_mesh import build_interaction_mesh, select_terrain_vertices
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.mapping import (
    HAND_PARTS,
    KEYPOINT_PARTS,
    height_ratio,
    human_keypoints,
    scale_keypoints,
)
from meshmimic_envs.retarget.metrics import retarget_metrics
from meshmimic_envs.retarget.penetration import correct_penetration
from meshmimic_envs.retarget.sqp import FrameGoals, solve_frame
from meshmimic_envs.robots import g1


@dataclass(frozen=True, eq=False)
class RetargetResult:
    """Everything a retargeting run produced (the clip and what the metrics need)."""

    clip: Clip
    """The G1 clip at ``cfg.clip_fps``."""
    qpos: np.ndarray  # (T, 36) at fps
    fps: float
    """Frame rate of ``qpos`` (the solve rate), Hz."""
    human_keypoints: np.ndarray  # (T, K, 3) scaled human, m
    human_contacts: np.ndarray  # (T, 4) bool
    robot_contacts: np.ndarray  # (T, 4) bool
    root_offsets: np.ndarray  # (T, 3) penetration correction, m
    scale: float
    seconds_per_frame: float
    """Solve time (meshes, SQP, penetration correction) per solved frame, s."""
    stance: np.ndarray | None = None  # (T, 2) bool
    """Feet the solve held as stance (human labels or robot-side stance), at ``fps``."""
    sole_offset: np.ndarray | None = None  # (T, 2) m
    """Marker-to-sole offset used for the feet's contact labels (:func:`estimate_sole_offset`)."""
    report: dict | None = None
    """What the run estimated (sole offsets per surface) and its warnings."""

    def metrics(self, terrain, *, model=None) -> dict:
        """:func:`metrics.retarget_metrics` of this run on ``terrain``, at the solve rate, with the
        robot-side stance measure (:func:`metrics.stance_metrics`) in ``model`` (default: the env
        model of ``terrain``) and the run's warnings (:func:`metrics.contact_warnings`)."""
        out = retarget_metrics(
            self.qpos,
            self.fps,
            terrain,
            self.human_contacts,
            seconds_per_frame=self.seconds_per_frame,
        )
        return self._with_stance(out, self.qpos, self.fps, terrain, model)

    def _with_stance(self, out: dict, qpos, fps, terrain, model) -> dict:
        from meshmimic_envs.retarget.metrics import contact_warnings, scene_model, stance_metrics

        stance = stance_metrics(qpos, fps, model if model is not None else scene_model(terrain))
        out["not_measured"].update(stance.pop("not_measured"))
        out["robot_stance"] = stance
        out["sole_offset"] = (self.report or {}).get("sole_offset")
        out["warnings"] = contact_warnings(self.human_keypoints, self.fps, self.human_contacts, out)
        return out

    def clip_metrics(self, terrain, *, model=None) -> dict:
        """The same metrics on the shipped clip (``cfg.clip_fps``), human contacts taken from the
        nearest solved frame: what a scene card reports."""
        from meshmimic_envs.clips.kinematics import qpos_from_clip

        nearest = np.clip(
            np.round(np.arange(self.clip.num_frames) * self.fps / self.clip.fps),
            0,
            len(self.qpos) - 1,
        ).astype(int)
        qpos = qpos_from_clip(self.clip)
        out = retarget_metrics(
            qpos,
            self.clip.fps,
            terrain,
            self.human_contacts[nearest],
            seconds_per_frame=self.seconds_per_frame,
        )
        return self._with_stance(out, qpos, self.clip.fps, terrain, model)


def check_terrain(terrain) -> None:
    """Raise :class:`InvalidTerrain` unless ``terrain`` offers ``sdf`` and ``surface_points``."""
    if terrain is None:
        raise InvalidTerrain(
            "retarget needs a terrain, got None (use Terrain.flat() for flat ground)"
        )
    for attr in ("sdf", "surface_points"):
        if not callable(getattr(terrain, attr, None)):
            raise InvalidTerrain(
                f"retarget needs a Terrain with .{attr}(), got {type(terrain).__name__}"
            )


def check_motion(motion) -> None:
    """Raise :class:`InvalidMotion` unless ``motion`` is a finite :class:`HumanMotion`."""
    if not isinstance(motion, HumanMotion):
        raise InvalidMotion(f"retarget needs a HumanMotion, got {type(motion).__name__}")
    bad = np.argwhere(~np.isfinite(motion.positions))
    if len(bad):
        raise InvalidMotion(
            f"{motion.source or 'HumanMotion'}: positions has non-finite values (first at frame "
            f"{bad[0][0]}, joint {motion.joint_names[bad[0][1]]!r})"
        )


def to_solve_rate(motion: HumanMotion, fps: float) -> HumanMotion:
    """``motion`` at ``fps``: every k-th frame when ``motion.fps / fps`` is an integer k, else
    interpolated."""
    ratio = motion.fps / fps
    if abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1:
        return motion.slice(0, None, int(round(ratio)))
    return motion.resample(fps)


def initial_qpos(keypoints: np.ndarray, kin: G1Kinematics, terrain) -> np.ndarray:
    """Default stance at the human pelvis, heading from the hips, lifted clear of the terrain."""
    q = g1.default_qpos()
    pelvis = keypoints[KEYPOINT_PARTS.index("pelvis")]
    hips = (
        keypoints[KEYPOINT_PARTS.index("left_hip")] - keypoints[KEYPOINT_PARTS.index("right_hip")]
    )
    yaw = float(np.arctan2(-hips[0], hips[1]))
    q[:3] = pelvis
    q[3:7] = Rotation.from_euler("z", yaw).as_quat(scalar_first=True)
    for _ in range(60):
        kin.set(q)
        dist, _ = terrain.sdf(kin.collision_points())
        low = float(np.min(np.asarray(dist) - kin.point_radius))
        if low >= 0.0:
            break
        q[2] += max(-low, 0.005)
    return q


def correction_sdf(terrain, qpos: np.ndarray, cfg: RetargetCfg, kin: G1Kinematics):
    """The SDF the penetration correction queries: ``terrain.sdf``, or with
    ``cfg.penetration_tsdf_voxel`` a TSDF of the terrain (ground included) over the robot's
    reach."""
    if cfg.penetration_tsdf_voxel is None:
        return terrain.sdf
    from meshmimic_envs.terrain import TSDF

    pts = kin.collision_points_trajectory(qpos).reshape(-1, 3)
    pad = cfg.penetration_tsdf_truncation + 0.3
    bounds = np.stack([pts.min(axis=0) - pad, pts.max(axis=0) + pad])
    tsdf = TSDF.from_mesh(
        terrain, cfg.penetration_tsdf_voxel, cfg.penetration_tsdf_truncation, bounds=bounds
    )
    return tsdf.query


def _foot_anchor(kin: G1Kinematics, q: np.ndarray, e: int, terrain, cfg: RetargetCfg):
    """Foot ``e``'s pose at ``q``; with ``cfg.anchor_onto_surface`` moved along the terrain normal
    at its lowest collision point until that point touches the surface."""
    kin.set(q)
    pos, rot = kin.body_pose(kin.foot_bodies[e])
    if cfg.anchor_onto_surface:
        idx = kin.foot_points[e]
        dist, grad = terrain.sdf(kin.collision_points()[idx])
        clear = np.asarray(dist) - kin.point_radius[idx]
        low = int(np.argmin(clear))
        if clear[low] > 0.0:
            pos = pos - clear[low] * np.asarray(grad)[low]
    return pos, rot


def robot_stance_window(
    keypoints: np.ndarray,
    fps: float,
    terrain,
    cfg: RetargetCfg,
    sole_offset: np.ndarray,
    human_contacts: np.ndarray,
) -> np.ndarray:
    """``(T, 2)`` bool: frames where the human foot permits a robot-side stance (see
    :func:`solve_trajectory`).

    A human foot is *planted-ish* while its toe stands less than ``cfg.stance_height`` above the
    terrain (after ``sole_offset``) and the slower of its toe and ankle (3-D speed) is below
    ``cfg.stance_speed``. A run of such frames without a human label is in the window where the
    toe is within ``cfg.stance_slide`` (horizontally) of its place at the run's slowest frame (a
    running stance: the foot lands at speed and the human labels, slower than ``contact_speed``,
    catch little or nothing of it: CMU 127_34's left foot on the platform, 2 frames, removed as a
    blip). A run with labels adds only the lead-in to its first label, within ``stance_slide`` of
    that label's toe (a touchdown at speed). Nothing is added after a label (the foot is lifting
    off) or between two labels (the foot is stepping: holding it would leave it behind).
    """
    from meshmimic_envs.retarget.mapping import FOOT_PARTS

    num = len(keypoints)
    out = np.zeros((num, 2), dtype=bool)
    if num < 2:
        return out
    hc = np.asarray(human_contacts, dtype=bool)[:, :2]
    for e, (ankle, toe) in enumerate(FOOT_PARTS):
        pa = keypoints[:, KEYPOINT_PARTS.index(ankle)]
        pt = keypoints[:, KEYPOINT_PARTS.index(toe)]
        speed = np.minimum(
            np.linalg.norm(np.gradient(pt, 1.0 / fps, axis=0), axis=1),
            np.linalg.norm(np.gradient(pa, 1.0 / fps, axis=0), axis=1),
        )
        height = np.asarray(terrain.sdf(pt)[0]) - sole_offset[:, e]
        ok = (height < cfg.stance_height) & (speed < cfg.stance_speed)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):  # runs [a, b)
            labelled = np.flatnonzero(hc[a:b, e]) + a
            if len(labelled):  # the lead-in to the run's first label only
                plant, a, b = labelled[0], a, labelled[0]
            else:
                plant = a + int(np.argmin(speed[a:b]))
            d = np.linalg.norm(pt[a:b, :2] - pt[plant, :2], axis=-1)
            out[a:b, e] = d < cfg.stance_slide
    return out


def solve_trajectory(
    keypoints: np.ndarray,
    fps: float,
    terrain,
    cfg: RetargetCfg,
    *,
    human_contacts: np.ndarray,
    stance_window: np.ndarray | None = None,
    human_terrain=None,
    deform_points: Callable[[np.ndarray], np.ndarray] | None = None,
    kin: G1Kinematics | None = None,
    stance_out: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame SQP over the scaled human keypoints (T, K, 3); returns (qpos (T, 36), root offsets
    (T, 3)).

    A foot is in stance at frame ``t`` when the human labels it (``human_contacts[t, e]``) or,
    with ``cfg.robot_stance``, inside a window where the human foot is near the terrain, slow and
    near a plant point (``stance_window[t, e]``, :func:`robot_stance_window`) once the robot
    foot's lowest collision point was within ``cfg.stance_touch_distance`` of the terrain on the
    previous frame. A foot not in stance (a swing foot) keeps ``cfg.swing_clearance`` above the
    terrain. A stance foot is pulled onto the surface until it touches
    (``anchor_touch_distance``), then held (hard equality) at its pose moved onto the surface
    (``cfg.anchor_onto_surface``). ``stance_out`` ((T, 2) bool), when given, receives the stance
    per frame.

    ``human_terrain`` is the terrain the human moved on (default ``terrain``); its surface samples
    are the human mesh's terrain vertices, and ``deform_points`` maps them into ``terrain`` (terrain
    augmentation).
    """
    kin = kin or G1Kinematics()
    human_terrain = human_terrain if human_terrain is not None else terrain
    rng = np.random.default_rng(cfg.seed)
    pool_h = np.asarray(human_terrain.surface_points(cfg.terrain_pool_points, rng), dtype=float)
    pool_r = pool_h if deform_points is None else np.asarray(deform_points(pool_h), dtype=float)
    tree = cKDTree(pool_h)
    far = rng.choice(len(pool_h), size=min(cfg.far_points, len(pool_h)), replace=False)
    dt = 1.0 / fps
    num = len(keypoints)
    qpos = np.empty((num, kin.nq))
    anchors: list[tuple[np.ndarray, np.ndarray] | None] = [None, None]
    hand_anchors: list[np.ndarray | None] = [None, None]
    clear_prev = np.full(4, np.inf)  # feet, hands: lowest collision clearance on the last frame
    stance_prev = [False, False]
    frames = range(num)
    if cfg.progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc="retarget", unit="frame")
    for t in frames:
        sel = select_terrain_vertices(
            keypoints[t],
            tree,
            far,
            per_keypoint=cfg.near_points_per_keypoint,
            radius=cfg.near_radius,
        )
        mesh = build_interaction_mesh(keypoints[t], pool_h[sel], pool_r[sel])
        goals = FrameGoals()
        for e in range(2):
            stance = bool(human_contacts[t, e]) or bool(
                cfg.robot_stance
                and stance_window is not None
                and stance_window[t, e]
                and (stance_prev[e] or clear_prev[e] < cfg.stance_touch_distance)
            )
            stance_prev[e] = stance
            if stance_out is not None:
                stance_out[t, e] = stance
            if stance and cfg.anchor_stance:
                if anchors[e] is None and t > 0 and clear_prev[e] < cfg.anchor_touch_distance:
                    anchors[e] = _foot_anchor(kin, qpos[t - 1], e, terrain, cfg)
                if anchors[e] is None:
                    goals.landing.append(e)
                else:
                    goals.anchors[kin.foot_bodies[e]] = anchors[e]
            else:
                anchors[e] = None
                if stance:
                    goals.landing.append(e)
            if not stance and cfg.swing_clearance > 0:
                goals.swing.append(e)
        for h in range(2):
            # A planted hand: its wrist position only, so the wrist can turn about it in a vault or
            # a climb; the landing pull stays on, else that turn lifts the palm off the surface.
            e = 2 + h
            if human_contacts[t, e]:
                goals.landing.append(e)
            if human_contacts[t, e] and cfg.anchor_hands:
                if hand_anchors[h] is None and t > 0 and clear_prev[e] < cfg.anchor_touch_distance:
                    kin.set(qpos[t - 1])
                    hand_anchors[h] = kin.body_pose(kin.hand_bodies[h])[0]
                if hand_anchors[h] is not None:
                    goals.position_anchors[kin.hand_bodies[h]] = hand_anchors[h]
            else:
                hand_anchors[h] = None
        if t == 0:
            q = solve_frame(
                kin,
                initial_qpos(keypoints[0], kin, terrain),
                None,
                mesh,
                terrain,
                cfg,
                goals=goals,
                iters=cfg.first_frame_iters,
                trust_region=cfg.first_trust_region,
                dt=dt,
                frame=0,
            )
        else:
            q = solve_frame(
                kin,
                qpos[t - 1],
                qpos[t - 1],
                mesh,
                terrain,
                cfg,
                goals=goals,
                iters=cfg.iters_per_frame,
                trust_region=cfg.trust_region,
                dt=dt,
                frame=t,
            )
        qpos[t] = q
        kin.set(q)
        dist, _ = terrain.sdf(kin.collision_points())
        clear = np.asarray(dist) - kin.point_radius
        clear_prev = np.array([clear[idx].min() for idx in kin.foot_points + kin.hand_points])
    offsets = np.zeros((num, 3))
    if cfg.penetration_correction:
        sdf = correction_sdf(terrain, qpos, cfg, kin)
        qpos, offsets = correct_penetration(
            qpos,
            sdf,
            tolerance=cfg.penetration_tolerance,
            near=cfg.penetration_near,
            sigma=cfg.penetration_smoothing,
            kin=kin,
        )
    return qpos, offsets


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
    from meshmimic_envs.clips.kinematics import clip_from_qpos
    from meshmimic_envs.clips.resample import resample_qpos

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
