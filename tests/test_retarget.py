"""MeshRetarget: known cases (standing on a box), constraints after every solve, errors, CLI,
augmentation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from meshmimic_envs.errors import InvalidMotion, InvalidTerrain, NameNotFound, RetargetFailed
from meshmimic_envs.human import HumanMotion, load_climb
from meshmimic_envs.retarget import RetargetCfg, retarget, retarget_detailed
from meshmimic_envs.retarget.augment import deform_points, retarget_augmented
from meshmimic_envs.retarget.contacts import end_effector_clearance
from meshmimic_envs.retarget.interaction_mesh import build_interaction_mesh
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.mapping import human_keypoints, scale_keypoints
from meshmimic_envs.retarget.sqp import FrameGoals, build_frame_qp, solve_frame, solve_frame_qp
from meshmimic_envs.robots import g1
from meshmimic_envs.terrain import Box, Terrain

BOX_TOP = 0.3


@pytest.fixture(scope="module")
def climb0() -> HumanMotion:
    return load_climb(0)


@pytest.fixture(scope="module")
def standing_on_box(climb0) -> tuple[HumanMotion, Terrain]:
    """Frame 0 of the real mocap (standing, arms out) held still for 8 frames at 30 Hz, on a 30 cm
    box."""
    pose = climb0.positions[0]
    pelvis = pose[climb0.joint_names.index("Hips")]
    pose = pose - np.array([pelvis[0], pelvis[1], 0.0]) + np.array([0.0, 0.0, BOX_TOP])
    motion = HumanMotion(
        climb0.joint_names,
        np.repeat(pose[None], 8, axis=0),
        30.0,
        dict(climb0.parts),
        source="climb0 frame 0 on a box",
    )
    box = Box(center=(0.0, 0.0, BOX_TOP / 2), half_extents=(0.4, 0.4, BOX_TOP / 2))
    return motion, Terrain.from_boxes([box], name="one_box")


@pytest.fixture(scope="module")
def standing_result(standing_on_box):
    motion, terrain = standing_on_box
    return retarget_detailed(motion, terrain, RetargetCfg(clip_fps=30.0))


def test_standing_on_box_feet_on_top_no_penetration_no_sliding(standing_on_box, standing_result):
    motion, terrain = standing_on_box
    res = standing_result
    assert res.human_contacts[:, :2].all() and not res.human_contacts[:, 2:].any()
    clear = end_effector_clearance(res.qpos, terrain)  # (T, 4)
    assert np.all(clear[:, :2] > -0.003) and np.all(clear[:, :2] < 0.02)  # feet touch the box top
    kin = G1Kinematics()
    for q in res.qpos:
        kin.set(q)
        for body in kin.foot_bodies:
            pos, _ = kin.body_pose(body)
            assert abs(pos[0]) < 0.4 and abs(pos[1]) < 0.4  # above the box, not beside it
            assert BOX_TOP < pos[2] < BOX_TOP + 0.08
    m = res.metrics(terrain)
    assert m["penetration_max_m"] < 0.003
    assert m["foot_sliding_mean_speed_mps"] < 1e-3 and m["foot_sliding_fraction"] == 0.0
    assert m["contact_preservation"] == 1.0
    assert m["joint_limit_violation_frames"] == 0.0 and m["velocity_limit_violation_frames"] == 0.0
    assert res.clip.contacts[:, :2].all()
    assert res.clip.terrain_id == "one_box" and res.clip.fps == 30.0


def test_clip_is_resampled_to_50hz(standing_on_box):
    motion, terrain = standing_on_box
    clip = retarget(motion, terrain, RetargetCfg(first_frame_iters=10))
    assert clip.fps == 50.0
    assert clip.num_frames == 12  # 7 / 30 s at 50 Hz -> frames 0..11
    assert clip.joint_names == g1.JOINT_NAMES and clip.contact_names == g1.CONTACT_NAMES


def test_constraints_hold_after_every_solve(climb0):
    """Real climbing frames: every frame's solve keeps joint and velocity limits exactly,
    non-penetration up to the linearisation error, and an anchored stance foot in place."""
    terrain = Terrain.from_mesh_files(_box_files(0), name="climb0")
    cfg = RetargetCfg(penetration_correction=False)
    res = retarget_detailed(climb0, terrain, cfg, frames=(300, 340))
    kin = G1Kinematics()
    lim = kin.joint_limits
    qj = res.qpos[:, 7:]
    assert np.all(qj >= lim[:, 0] - 1e-12) and np.all(qj <= lim[:, 1] + 1e-12)
    assert np.all(np.abs(np.diff(qj, axis=0)) <= kin.velocity_limits / res.fps + 1e-9)
    assert end_effector_clearance(res.qpos, terrain).min() > -0.005
    from meshmimic_envs.retarget.metrics import penetration_depth

    assert penetration_depth(res.qpos, terrain, kin).max() < 0.005
    clear = end_effector_clearance(res.qpos, terrain, kin)
    held = 0
    st = res.stance
    for t in range(2, len(res.qpos)):
        for e in range(2):
            # anchored at t-1 (stance since t-2, touching at t-2) and still at t: held in place,
            # and on the surface (the anchor was moved onto it)
            if st[t, e] and st[t - 1, e] and st[t - 2, e] and clear[t - 2, e] < 0.02:
                kin.set(res.qpos[t - 1])
                p0, _ = kin.body_pose(kin.foot_bodies[e])
                kin.set(res.qpos[t])
                p1, _ = kin.body_pose(kin.foot_bodies[e])
                assert np.linalg.norm(p1 - p0) < 2e-3
                assert abs(clear[t, e]) < 2e-3
                held += 1
    assert held > 20


def test_one_qp_satisfies_its_constraints(standing_on_box):
    motion, terrain = standing_on_box
    kin = G1Kinematics()
    kp = scale_keypoints(human_keypoints(motion), 0.83)[0]
    mesh = build_interaction_mesh(kp, terrain.surface_points(60, np.random.default_rng(0)))
    cfg = RetargetCfg()
    for sink, anchored in (
        (0.0, True),
        (0.01, False),
    ):  # clear by 4 mm and anchored; 6 mm inside, free
        q = g1.default_qpos()
        q[2] += BOX_TOP - sink
        kin.set(q)
        anchor = {kin.foot_bodies[0]: kin.body_pose(kin.foot_bodies[0])} if anchored else {}
        qp = build_frame_qp(
            kin,
            q,
            q,
            mesh,
            terrain,
            cfg,
            goals=FrameGoals(anchors=anchor),
            trust_region=0.1,
            dt=1 / 30,
        )
        dq = solve_frame_qp(qp)
        assert dq is not None and len(qp.h) > 0 and len(qp.b) == (6 if anchored else 0)
        assert np.all(qp.G @ dq <= qp.h + 1e-6)
        if anchored:
            np.testing.assert_allclose(qp.A @ dq, qp.b, atol=1e-6)
        else:
            assert np.any(qp.h < 0)  # the sunk spheres must move out
        assert np.all(dq >= qp.lb - 1e-7) and np.all(dq <= qp.ub + 1e-7)


def test_infeasible_qp_raises_with_frame_and_constraints(standing_on_box):
    motion, terrain = standing_on_box
    kin = G1Kinematics()
    kp = scale_keypoints(human_keypoints(motion), 0.83)[0]
    mesh = build_interaction_mesh(kp, terrain.surface_points(60, np.random.default_rng(0)))
    q = g1.default_qpos()
    q[2] += BOX_TOP
    kin.set(q)
    pos, rot = kin.body_pose(kin.foot_bodies[0])
    far = {
        kin.foot_bodies[0]: (pos + np.array([0.5, 0.0, 0.0]), rot)
    }  # 50 cm away, 1 cm trust region
    cfg = RetargetCfg(soften_on_infeasible=False)
    with pytest.raises(
        RetargetFailed,
        match=r"frame 7: the QP is infeasible .*stance anchor left_ankle_roll_link x",
    ):
        solve_frame(
            kin,
            q,
            q,
            mesh,
            terrain,
            cfg,
            goals=FrameGoals(anchors=far),
            iters=2,
            trust_region=0.01,
            dt=1 / 30,
            frame=7,
        )


def test_nan_motion_raises(climb0):
    pos = climb0.positions[:5].copy()
    pos[3, 2] = np.nan
    with pytest.raises(InvalidMotion, match="non-finite values .*frame 3"):
        HumanMotion(climb0.joint_names, pos, 30.0, dict(climb0.parts))
    motion = HumanMotion(climb0.joint_names, climb0.positions[:5].copy(), 30.0, dict(climb0.parts))
    motion.positions[2, 0] = np.inf  # arrays stay mutable: retarget checks again
    with pytest.raises(InvalidMotion, match="non-finite values .*frame 2"):
        retarget(motion, Terrain.flat())


def test_unknown_joints_and_missing_parts_raise(climb0):
    parts = dict(climb0.parts) | {"head": "NoSuchJoint"}
    with pytest.raises(NameNotFound, match="unknown joint 'NoSuchJoint'"):
        HumanMotion(climb0.joint_names, climb0.positions[:3], 30.0, parts)
    parts = {k: v for k, v in climb0.parts.items() if k != "left_toe"}
    motion = HumanMotion(climb0.joint_names, climb0.positions[:3], 30.0, parts)
    with pytest.raises(NameNotFound, match="unknown body part 'left_toe'"):
        retarget(motion, Terrain.flat())


def test_no_terrain_raises(climb0):
    with pytest.raises(InvalidTerrain, match="needs a terrain, got None"):
        retarget(climb0.slice(0, 4), None)
    with pytest.raises(InvalidTerrain, match=r"needs a Terrain with .sdf\(\)"):
        retarget(climb0.slice(0, 4), "flat")


def test_deform_points_known_answers():
    old = Terrain.from_boxes([Box(center=(0.0, 0.0, 0.235), half_extents=(0.5, 0.5, 0.235))])
    new = old.resized(0, height=0.60)
    pts = np.array(
        [
            [0.1, 0.2, 0.47],  # on the top: rises with it
            [0.1, 0.2, 0.80],  # above the top: shifted by the height change
            [0.5, 0.0, 0.235],  # on a side at half height: stays at half height
            [3.0, 3.0, 0.0],  # far away: unchanged
            [0.65, 0.0, 0.47],
        ]
    )  # 15 cm beside the box (falloff 30 cm): half the displacement
    out = deform_points(pts, old, new, falloff=0.3)
    np.testing.assert_allclose(out[:, 2], [0.60, 0.93, 0.30, 0.0, 0.47 + 0.5 * 0.13], atol=1e-9)
    np.testing.assert_allclose(out[:, :2], pts[:, :2], atol=1e-9)


def test_augmented_box_moves_the_stance_to_the_new_top(standing_on_box):
    motion, terrain = standing_on_box
    res, new = retarget_augmented(
        motion, terrain, RetargetCfg(clip_fps=30.0), box_index=0, height=0.4
    )
    assert new.boxes[0].top_height == pytest.approx(0.4)
    clear = end_effector_clearance(res.qpos, new)
    assert np.all(clear[:, :2] > -0.003) and np.all(clear[:, :2] < 0.02)
    assert res.metrics(new)["penetration_max_m"] < 0.003


def test_cli_writes_clip_and_metrics(tmp_path, standing_on_box, capsys):
    from meshmimic_envs.cli import main
    from meshmimic_envs.clips.clip import Clip

    motion, terrain = standing_on_box
    motion.save(tmp_path / "motion.npz")
    terrain.save(tmp_path / "terrain")
    out = tmp_path / "out" / "clip.npz"
    rc = main(
        [
            "retarget",
            "--motion",
            str(tmp_path / "motion.npz"),
            "--terrain",
            str(tmp_path / "terrain"),
            "--out",
            str(out),
            "--frames",
            "0:5",
            "--fps",
            "30",
        ]
    )
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((tmp_path / "out" / "clip.metrics.json").read_text())
    assert printed == saved and saved["frames"] == 5 and saved["penetration_max_m"] < 0.003
    assert (
        json.loads((tmp_path / "out" / "clip.config.json").read_text())["cfg"]["solve_fps"] == 30.0
    )
    assert Clip.load(out).fps == 50.0
    assert (
        main(
            [
                "retarget",
                "--motion",
                str(tmp_path / "motion.npz"),
                "--terrain",
                str(tmp_path / "terrain"),
                "--out",
                str(out),
                "--frames",
                "x",
            ]
        )
        == 2
    )


def _box_files(i: int):
    from meshmimic_envs import assets

    return assets.climb_box_files(i)


def test_infeasible_qp_falls_back_to_soft_anchors_and_no_deeper_penetration(standing_on_box):
    """The same infeasible frame with the fallbacks on: the step is taken, no sphere goes deeper."""
    motion, terrain = standing_on_box
    kin = G1Kinematics()
    kp = scale_keypoints(human_keypoints(motion), 0.83)[0]
    mesh = build_interaction_mesh(kp, terrain.surface_points(60, np.random.default_rng(0)))
    q = g1.default_qpos()
    q[2] += BOX_TOP - 0.02  # feet 2 cm inside the box top
    kin.set(q)
    before = np.asarray(terrain.sdf(kin.collision_points())[0]) - kin.point_radius
    pos, rot = kin.body_pose(kin.foot_bodies[0])
    far = {kin.foot_bodies[0]: (pos + np.array([0.5, 0.0, 0.0]), rot)}
    out = solve_frame(
        kin,
        q,
        q,
        mesh,
        terrain,
        RetargetCfg(),
        goals=FrameGoals(anchors=far),
        iters=2,
        trust_region=0.01,
        dt=1 / 30,
        frame=7,
    )
    kin.set(out)
    after = np.asarray(terrain.sdf(kin.collision_points())[0]) - kin.point_radius
    inside = before < 0
    assert inside.any() and np.all(after[inside] >= before[inside] - 1e-3)


@pytest.fixture(scope="module")
def vault():
    """SV1's authored one-handed vault (the left hand planted on the 55 cm box for 0.26 s) and its
    box, solved at 50 Hz with and without hand anchoring."""
    from meshmimic_envs.scenes.build import source_motion_and_terrain
    from meshmimic_envs.scenes.recipes import scene_recipe

    motion, terrain, _ = source_motion_and_terrain(scene_recipe("SV1"))
    runs = {
        anchor: retarget_detailed(motion, terrain, RetargetCfg(solve_fps=50.0, anchor_hands=anchor))
        for anchor in (True, False)
    }
    return terrain, runs


def _wrist_positions(qpos: np.ndarray, h: int) -> np.ndarray:
    kin = G1Kinematics()
    out = []
    for q in qpos:
        kin.set(q)
        out.append(kin.body_pose(kin.hand_bodies[h])[0])
    return np.array(out)


def test_supporting_hand_is_held_while_the_human_hand_is_planted(vault):
    """Known answer: from the frame after the robot's left hand touches the box top (clearance <
    anchor_touch_distance) to the end of the human's hand contact, its wrist yaw link stays where
    it touched down, to < 1 mm; without hand anchoring the same wrist slides over 1 cm there."""
    terrain, runs = vault
    res = runs[True]
    human = np.flatnonzero(res.human_contacts[:, 2])
    assert len(human) >= 10 and np.all(np.diff(human) == 1)  # one plant, >= 0.2 s at 50 Hz
    assert not res.human_contacts[:, 3].any()  # the right hand never supports
    clear = end_effector_clearance(res.qpos, terrain)[:, 2]
    touch = next(t for t in human if clear[t - 1] < RetargetCfg().anchor_touch_distance)
    held = np.arange(touch, human[-1] + 1)
    assert len(held) >= 10
    wrist = _wrist_positions(res.qpos, 0)
    assert np.linalg.norm(wrist[held] - wrist[touch - 1], axis=1).max() < 1e-3
    assert np.all(clear[held] < 0.02)  # the palm stays on the top while the wrist turns
    assert res.robot_contacts[:, 2].sum() >= 10 and not res.robot_contacts[:, 3].any()
    assert res.metrics(terrain)["penetration_max_m"] <= 0.01
    free = _wrist_positions(runs[False].qpos, 0)
    assert np.linalg.norm(free[held] - free[touch - 1], axis=1).max() > 0.01


def test_unreproduced_hand_contact_lowers_hand_preservation(vault):
    """The vault's planted hand: kept (near and still) with hand anchoring; without it the wrist
    slides over the top and the hand contact preservation drops."""
    terrain, runs = vault
    kept = runs[True].metrics(terrain)["contact_preservation_hands"]
    slid = runs[False].metrics(terrain)["contact_preservation_hands"]
    assert kept >= 0.9 and slid < kept - 0.2


def test_unreachable_hand_anchor_is_named_or_softened(standing_on_box):
    """A hand anchor 50 cm away with a 1 cm trust region: RetargetFailed names it without the
    fallbacks; with them, the soft anchor pulls the wrist towards it."""
    motion, terrain = standing_on_box
    kin = G1Kinematics()
    kp = scale_keypoints(human_keypoints(motion), 0.83)[0]
    mesh = build_interaction_mesh(kp, terrain.surface_points(60, np.random.default_rng(0)))
    q = g1.default_qpos()
    q[2] += BOX_TOP
    kin.set(q)
    start = kin.body_pose(kin.hand_bodies[0])[0]
    target = start + np.array([0.5, 0.0, 0.0])
    goals = FrameGoals(position_anchors={kin.hand_bodies[0]: target})
    kwargs = dict(goals=goals, iters=2, trust_region=0.01, dt=1 / 30, frame=3)
    with pytest.raises(RetargetFailed, match=r"frame 3: .*hand anchor left_wrist_yaw_link x"):
        solve_frame(kin, q, q, mesh, terrain, RetargetCfg(soften_on_infeasible=False), **kwargs)
    out = solve_frame(kin, q, q, mesh, terrain, RetargetCfg(), **kwargs)
    kin.set(out)
    assert kin.body_pose(kin.hand_bodies[0])[0][0] > start[0] + 0.005
