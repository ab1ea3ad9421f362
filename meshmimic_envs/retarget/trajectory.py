"""The per-frame solve over a whole trajectory: the first frame's pose, the stance / swing /
anchor goals of each frame, the SQP warm-started from the previous frame, then the penetration
correction."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from meshmimic_envs.retarget.config import RetargetCfg
from meshmimic_envs.retarget.interaction_mesh import build_interaction_mesh, select_terrain_vertices
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.mapping import KEYPOINT_PARTS
from meshmimic_envs.retarget.penetration import correct_penetration
from meshmimic_envs.retarget.sqp import FrameGoals, solve_frame
from meshmimic_envs.retarget.stance import foot_anchor, still_feet
from meshmimic_envs.robots import g1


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
    pulled_prev = [False, False]
    still = still_feet(keypoints, fps) < cfg.stance_pull_speed  # (T, 2)
    pull = cfg.stance_pull_speed > 0  # the first frame pulls any window foot (the env starts there)
    frames = range(num)
    if cfg.progress:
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
        if cfg.base_accel_limit is not None and t >= 2:
            goals.base_step = qpos[t - 1, :3] - qpos[t - 2, :3]
        for e in range(2):
            in_window = bool(cfg.robot_stance and stance_window is not None and stance_window[t, e])
            # a pulled foot lands as a labelled one does: held once within the anchors' touch
            # distance (and moved onto the surface)
            touch = cfg.anchor_touch_distance if pulled_prev[e] else cfg.stance_touch_distance
            stance = bool(human_contacts[t, e]) or (
                in_window and (stance_prev[e] or clear_prev[e] < touch)
            )
            # a standing human foot (in the window and still) that the robot foot has not reached
            # is pulled onto the surface, as a labelled one is: else a foot the labels miss stays
            # wherever the mesh puts it (CB2's stood 7-9 cm above the floor for 1.4 s)
            approach = in_window and not stance and (bool(still[t, e]) or (t == 0 and pull))
            pulled_prev[e] = approach
            stance_prev[e] = stance
            if stance_out is not None:
                stance_out[t, e] = stance
            if stance and cfg.anchor_stance:
                if anchors[e] is None and t > 0 and clear_prev[e] < cfg.anchor_touch_distance:
                    anchors[e] = foot_anchor(kin, qpos[t - 1], e, terrain, cfg)
                if anchors[e] is None:
                    goals.landing.append(e)
                else:
                    goals.anchors[kin.foot_bodies[e]] = anchors[e]
            else:
                anchors[e] = None
                if stance:
                    goals.landing.append(e)
            if approach:
                goals.landing.append(e)
            elif not stance and cfg.swing_clearance > 0:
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

            def solve_first(q0, trust_region, mesh=mesh, goals=goals):
                return solve_frame(
                    kin,
                    q0,
                    None,
                    mesh,
                    terrain,
                    cfg,
                    goals=goals,
                    iters=cfg.first_frame_iters,
                    trust_region=trust_region,
                    dt=dt,
                    frame=0,
                )

            q = solve_first(initial_qpos(keypoints[0], kin, terrain), cfg.first_trust_region)
            if cfg.anchor_first_frame and cfg.anchor_stance:
                # the landing pull alone leaves a first-frame foot centimetres above the surface
                # (CB2's 1.4 and 2.3 cm: the env's initial state, which then drops): a landing
                # foot is held on the surface from the first frame on
                held = [e for e in goals.landing if e < 2]
                for e in held:
                    anchors[e] = foot_anchor(kin, q, e, terrain, cfg)
                    goals.anchors[kin.foot_bodies[e]] = anchors[e]
                    stance_prev[e] = True
                    if stance_out is not None:
                        stance_out[0, e] = True
                if held:
                    q = solve_first(q, cfg.trust_region)
                    for e in held:  # the solve's linearised equality leaves ~0.5 mm: hold it
                        anchors[e] = foot_anchor(kin, q, e, terrain, cfg)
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
            capsules=cfg.capsule_closest_points,
        )
    return qpos, offsets
