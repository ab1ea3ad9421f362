"""Splicing an authored jump onto a capture and freeing an arm (meshmimic_envs.motions), and
the several-box terrain augmentation JCD1 uses."""

import numpy as np
import pytest

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human import BODY_PARTS, load_climb
from meshmimic_envs.motions.arm import ArmEdit, free_arm
from meshmimic_envs.motions.blend import blend_poses
from meshmimic_envs.motions.jump import author_jump_onto_box
from meshmimic_envs.motions.skeleton import DEFAULT_SKELETON, heading, skeleton_of, to_body_parts
from meshmimic_envs.motions.splice import prepend_jump_onto_box
from meshmimic_envs.scenes.recipes import scene_recipe
from meshmimic_envs.scenes.sources import author

IDX = {p: k for k, p in enumerate(BODY_PARTS)}
LIMBS = [
    (f"{s}_{a}", f"{s}_{b}")
    for s in ("left", "right")
    for a, b in (("hip", "knee"), ("knee", "ankle"), ("shoulder", "elbow"), ("elbow", "hand"))
]


def _length(pos, a, b):
    return np.linalg.norm(pos[:, IDX[a]] - pos[:, IDX[b]], axis=-1)


@pytest.fixture(scope="module")
def climb1():
    return to_body_parts(load_climb(1))


@pytest.fixture(scope="module")
def terrain1():
    from meshmimic_envs.assets import climb_box_files
    from meshmimic_envs.terrain import Terrain

    return Terrain.from_mesh_files(climb_box_files(1))


@pytest.fixture(scope="module")
def spliced(climb1, terrain1):
    capture = climb1.slice(240, 481)  # 2.0-4.0 s: standing on the 18 cm box, hands reach out
    motion, report = prepend_jump_onto_box(
        capture, terrain1, box_index=1, landing_reach=0.2, landing_lean=0.4
    )
    return capture, motion, report


def test_skeleton_of_measures_the_default_skeleton():
    # JB1 is solved on DEFAULT_SKELETON: measuring it standing at t = 0 on the floor gives it back
    sk = skeleton_of(author(scene_recipe("JB1").motion).motion, frame=0, support_z=0.0)
    for name in ("thigh", "shank", "upper_arm", "forearm", "ankle_height", "stand_pelvis_z"):
        assert getattr(sk, name) == pytest.approx(getattr(DEFAULT_SKELETON, name), abs=1e-6), name
    for name in ("foot_vec", "hip_offset", "shoulder_offset"):
        np.testing.assert_allclose(getattr(sk, name), getattr(DEFAULT_SKELETON, name), atol=1e-6)
    # the head and spine offsets keep their lengths (directions are the authored convention)
    for name in ("head_offset", "spine_offset"):
        assert np.linalg.norm(getattr(sk, name)) == pytest.approx(
            np.linalg.norm(getattr(DEFAULT_SKELETON, name)), abs=1e-6
        )


def test_the_default_skeleton_reproduces_jb1_exactly():
    given = author_jump_onto_box(box_height=0.4, skeleton=DEFAULT_SKELETON).motion.positions
    np.testing.assert_array_equal(given, author(scene_recipe("JB1").motion).motion.positions)


def test_blend_keeps_ends_and_segment_lengths(climb1):
    a, b = climb1.positions[1200:1210], climb1.positions[360:370]  # on the high box / climbing
    w = np.linspace(0.0, 1.0, 10)
    out = blend_poses(a, b, w)
    np.testing.assert_allclose(out[0], a[0], atol=1e-9)
    np.testing.assert_allclose(out[-1], b[-1], atol=1e-9)
    mix = (1 - w)[:, None, None] * a + w[:, None, None] * b
    for end in ("left_hand", "right_hand", "left_ankle", "right_ankle", "pelvis"):
        np.testing.assert_allclose(out[:, IDX[end]], mix[:, IDX[end]], atol=1e-9)
    for j, k in LIMBS:  # constant lengths in the capture, so constant through the blend
        np.testing.assert_allclose(_length(out, j, k), _length(a, j, k), atol=1e-6)


def test_jump_ends_in_the_captures_first_pose(spliced, terrain1):
    capture, motion, report = spliced
    n = report.jump_frames
    pos = motion.positions
    # the last authored frame before the cross-fade is the capture's first pose (pelvis, heading,
    # feet), and after the cross-fade the capture is unchanged
    np.testing.assert_allclose(
        pos[n - 1, IDX["pelvis"]], capture.positions[0, IDX["pelvis"]], atol=5e-3
    )
    assert heading(pos[n - 1]) == pytest.approx(heading(capture.positions[0]), abs=0.01)
    for foot in ("left_ankle", "right_ankle", "left_toe", "right_toe"):
        assert np.linalg.norm(pos[n - 1, IDX[foot]] - capture.positions[0, IDX[foot]]) < 0.015
    np.testing.assert_array_equal(
        pos[n + report.blend_frames :], capture.positions[report.blend_frames :]
    )
    # feet do not slide through the cross-fade, nor sink into the terrain anywhere in the jump
    feet = [IDX[p] for p in ("left_ankle", "right_ankle", "left_toe", "right_toe")]
    blend = pos[n - 1 : n + report.blend_frames, feet]
    speed = np.linalg.norm(np.diff(blend[..., :2], axis=0), axis=-1) * motion.fps
    assert speed.max() < 0.05  # m/s, horizontal
    assert report.max_foot_penetration == 0.0
    # it takes off from the floor behind the box and lands on it
    box = terrain1.boxes[1]
    ankles0 = pos[0, [IDX["left_ankle"], IDX["right_ankle"]]]
    assert np.all(ankles0[:, 2] < 0.12) and np.all(terrain1.sdf(ankles0)[0] > 0.05)
    assert np.all(
        np.abs(
            pos[n - 1, [IDX["left_ankle"], IDX["right_ankle"]], 2]
            - box.top_height
            - report.skeleton["ankle_height"]
        )
        < 0.01
    )
    # one skeleton throughout: the authored limbs have the capture's lengths
    for j, k in LIMBS:
        np.testing.assert_allclose(
            _length(pos, j, k), np.median(_length(capture.positions, j, k)), atol=2e-4
        )


def test_jump_needs_a_first_frame_on_the_box(climb1, terrain1):
    with pytest.raises(InvalidConfig, match="does not stand on box 1"):
        prepend_jump_onto_box(climb1.slice(1200, 1300), terrain1, box_index=1)  # on the high box


def test_freed_arm_moves_with_the_torso_and_keeps_its_lengths(climb1):
    m = climb1.slice(1200, 1561)  # 10.0-13.0 s
    edit = ArmEdit(side="right", start=0.5, end=2.5, fade=0.4, donor=0.0)
    out = free_arm(m, edit).positions
    t = np.arange(m.num_frames) / m.fps
    outside = (t < edit.start) | (t > edit.end)
    np.testing.assert_array_equal(out[outside], m.positions[outside])
    kept = [IDX[p] for p in BODY_PARTS if p not in ("right_elbow", "right_hand")]
    np.testing.assert_array_equal(out[:, kept], m.positions[:, kept])
    for j, k in LIMBS:
        np.testing.assert_allclose(_length(out, j, k), _length(m.positions, j, k), atol=1e-9)

    def arm_in_torso(pos):
        y = pos[:, IDX["left_shoulder"]] - pos[:, IDX["right_shoulder"]]
        y /= np.linalg.norm(y, axis=-1, keepdims=True)
        z = pos[:, IDX["spine"]] - pos[:, IDX["pelvis"]]
        z -= np.sum(z * y, -1, keepdims=True) * y
        z /= np.linalg.norm(z, axis=-1, keepdims=True)
        axes = np.stack([np.cross(y, z), y, z], -1)
        rel = pos[:, [IDX["right_elbow"], IDX["right_hand"]]] - pos[:, [IDX["right_shoulder"]]]
        return np.einsum("tij,tki->tkj", axes, rel)

    full = (t >= edit.start + edit.fade) & (t <= edit.end - edit.fade)
    donor = arm_in_torso(m.positions[:1])  # (IK clamps a straight arm to 1 - 1e-6 of its reach)
    np.testing.assert_allclose(arm_in_torso(out[full]), np.repeat(donor, full.sum(), 0), atol=1e-5)
    with pytest.raises(InvalidConfig, match="side must be"):
        free_arm(m, ArmEdit(side="middle", start=0.5, end=2.5, fade=0.4, donor=0.0))


def test_several_boxes_resized_keep_every_surface_point_on_the_new_surface(terrain1):
    from meshmimic_envs.retarget.augment import deform_points
    from meshmimic_envs.scenes.build import deform_each_box

    new = terrain1.resized(0, height=0.60).resized(1, height=0.20)
    pts = np.asarray(terrain1.surface_points(3000, np.random.default_rng(0)))
    moved = deform_each_box(pts, terrain_old=terrain1, terrain_new=new)
    np.testing.assert_allclose(new.sdf(moved)[0], 0.0, atol=1e-9)
    # box by box, the two side-by-side boxes drag each other's surfaces off (why it exists)
    assert np.abs(new.sdf(deform_points(pts, terrain1, new))[0]).max() > 0.01
    # one box resized: the same as deform_points away from the other box
    one = terrain1.resized(1, height=0.20)
    far = terrain1.boxes[0].center[1] - pts[:, 1] > 0.6
    np.testing.assert_allclose(
        deform_each_box(pts[far], terrain_old=terrain1, terrain_new=one),
        deform_points(pts[far], terrain1, one),
        atol=1e-12,
    )
