"""BVH importer and skeleton mapping: known answers, channel orders, CMU files, bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from meshmimic_envs.assets import cmu_dir
from meshmimic_envs.errors import InvalidMotion, NameNotFound
from meshmimic_envs.human.bvh import (
    CMU_METRES_PER_UNIT,
    bvh_forward_kinematics,
    detect_scale,
    load_bvh,
    read_bvh,
)
from meshmimic_envs.human.motion import BODY_PARTS
from meshmimic_envs.human.skeletons import detect_convention, map_body_parts
from meshmimic_envs.human.surface import standing_height

# A hip and a knee below a root; file Y up, units cm. Root channels in the order Z X Y.
SMALL = """HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftUpLeg
  {{
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftLeg
    {{
      OFFSET 0 -40 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {{
        OFFSET 0 -40 0
      }}
    }}
  }}
}}
MOTION
Frames: {n}
Frame Time: 0.01
{rows}
"""
FRAMES = [
    "0 90 0  0 0 0  0 0 0  0 0 0",  # rest
    "0 90 0  0 0 0  0 -90 0  0 90 0",  # hip flexed 90 deg, knee flexed back 90 deg
    "0 90 0  90 0 90  0 0 0  0 0 0",  # root Rz(90) Ry(90)
]


def _write(tmp_path, text, name="small.bvh"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_known_answer_positions(tmp_path):
    path = _write(tmp_path, SMALL.format(n=3, rows="\n".join(FRAMES)))
    m = load_bvh(path, up="y", scale=0.01, strict=False)
    assert m.joint_names == ("Hips", "LeftUpLeg", "LeftLeg", "LeftLeg_end")
    assert m.fps == 100.0
    # Without a right hip the Y-up file is taken to face +Z: world (x, y, z) = file (z, x, y).
    # Frame 0 (rest): Hips (0, 90, 0) cm -> (0, 0, 0.9) m; hip (10, 90, 0) -> (0, 0.1, 0.9);
    # knee (10, 50, 0) -> (0, 0.1, 0.5); end (10, 10, 0) -> (0, 0.1, 0.1).
    np.testing.assert_allclose(
        m.positions[0], [[0, 0, 0.9], [0, 0.1, 0.9], [0, 0.1, 0.5], [0, 0.1, 0.1]], atol=1e-12
    )
    # Frame 1: Rx(-90) (0, -40, 0) = (0, 0, 40): knee at file (10, 90, 40) -> world (0.4, 0.1, 0.9);
    # the knee's Rx(+90) undoes the hip's, so the shank hangs: end (10, 50, 40) -> (0.4, 0.1, 0.5).
    np.testing.assert_allclose(m.positions[1, 2], [0.4, 0.1, 0.9], atol=1e-12)
    np.testing.assert_allclose(m.positions[1, 3], [0.4, 0.1, 0.5], atol=1e-12)
    # Frame 2: R = Rz(90) Ry(90) (file order, intrinsic). Ry(90) (10, 0, 0) = (0, 0, -10), Rz keeps
    # it: hip at file (0, 90, -10) -> world (-0.1, 0, 0.9). Knee: Ry(90) (0, -40, 0) = (0, -40, 0),
    # Rz(90) (0, -40, 0) = (40, 0, 0): file (40, 90, -10) -> world (-0.1, 0.4, 0.9).
    np.testing.assert_allclose(m.positions[2, 1], [-0.1, 0.0, 0.9], atol=1e-12)
    np.testing.assert_allclose(m.positions[2, 2], [-0.1, 0.4, 0.9], atol=1e-12)


def _chain_bvh(root_channels, joint_channels, rows):
    return (
        f"""HIERARCHY
ROOT Hips
{{
  OFFSET 1 2 3
  CHANNELS {len(root_channels)} {" ".join(root_channels)}
  JOINT A
  {{
    OFFSET 0 5 1
    CHANNELS {len(joint_channels)} {" ".join(joint_channels)}
    End Site
    {{
      OFFSET 2 3 4
    }}
  }}
}}
MOTION
Frames: {len(rows)}
Frame Time: 0.0333333
"""
        + "\n".join(" ".join(f"{v:.9f}" for v in r) for r in rows)
        + "\n"
    )


@pytest.mark.parametrize("order", ["ZXY", "ZYX", "XYZ", "YXZ", "XZY", "YZX"])
def test_channel_orders_agree(tmp_path, order):
    """One rotation in two channel orders, position channels permuted: the same FK."""
    rng = np.random.default_rng(0)
    rots = Rotation.random(4, random_state=1)
    root_rot = Rotation.random(4, random_state=2)
    trans = rng.normal(size=(4, 3)) * 10
    ref_rows = np.concatenate(
        [trans, root_rot.as_euler("XYZ", degrees=True), rots.as_euler("XYZ", degrees=True)], axis=1
    )
    ref = _chain_bvh(
        ["Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"],
        ["Xrotation", "Yrotation", "Zrotation"],
        ref_rows,
    )
    rot_names = [f"{a}rotation" for a in order]
    alt_rows = np.concatenate(
        [
            trans[:, [2, 0, 1]],
            root_rot.as_euler(order, degrees=True),
            rots.as_euler(order, degrees=True),
        ],
        axis=1,
    )
    alt = _chain_bvh(["Zposition", "Xposition", "Yposition", *rot_names], rot_names, alt_rows)
    p_ref = bvh_forward_kinematics(read_bvh(_write(tmp_path, ref, "ref.bvh")))
    p_alt = bvh_forward_kinematics(read_bvh(_write(tmp_path, alt, "alt.bvh")))
    np.testing.assert_allclose(p_alt, p_ref, atol=1e-9)
    # Direct check of the formula for the end site: x_end = x_A + R_root R_A (2, 3, 4).
    r_root, r_a = root_rot.as_matrix(), rots.as_matrix()
    x_a = trans + np.einsum("tab,b->ta", r_root, [0.0, 5.0, 1.0])
    x_end = x_a + np.einsum("tab,tbc,c->ta", r_root, r_a, [2.0, 3.0, 4.0])
    np.testing.assert_allclose(p_ref[:, 2], x_end, atol=1e-9)


def test_six_channel_joint_replaces_offset(tmp_path):
    """LAFAN-style files give every joint 6 channels; position channels replace the OFFSET."""
    rows = np.array([[0, 0, 0, 0, 0, 0, 0, 5, 1, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0, 7, 1, 0, 0, 0]])
    six = ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
    text = _chain_bvh(six, six, rows).replace("OFFSET 1 2 3", "OFFSET 0 0 0")
    pos = bvh_forward_kinematics(read_bvh(_write(tmp_path, text)))
    np.testing.assert_allclose(pos[0, 1], [0, 5, 1])  # equals the OFFSET (0 5 1)
    np.testing.assert_allclose(pos[1, 1], [0, 7, 1])  # the channel value, not OFFSET + channel


def test_detect_scale():
    assert detect_scale(170.0) == ("cm", 0.01)
    assert detect_scale(1.75)[0] == "m"
    assert detect_scale(1.6 / CMU_METRES_PER_UNIT)[0] == "cmu"
    assert detect_scale(1700.0)[0] == "mm"


CMU_FILES = [
    "cmu_07_01_walk_30fps.bvh",
    "cmu_127_34_run_over_step_onto_obstacle_30fps.bvh",
    "cmu_81_14_climb_backwards_off_ledge_window_30fps.bvh",
]


def _cmu_dir():
    """The CMU clips' folder; without them (a user's clone) these tests skip and say how to get
    them. CI and developers have them in ../shared/data/cmu (.ci/run sets MESHMIMIC_CMU_DIR)."""
    from meshmimic_envs.errors import AssetUnavailable

    try:
        return cmu_dir()
    except AssetUnavailable as exc:
        pytest.skip(str(exc))


@pytest.mark.parametrize("name", CMU_FILES)
def test_cmu_files_load(name):
    path = _cmu_dir() / name
    m = load_bvh(path)
    rest = load_bvh(path, rest_pose=True)
    assert m.fps == 30.0
    assert "0.056444 m/unit [cmu]" in m.source and "up y" in m.source
    assert set(m.parts) == set(BODY_PARTS)
    assert sum(n.endswith("_end") for n in m.joint_names) == 7
    # Rest stature (joints plus the proxy head sphere and soles): 1.47-1.62 m here.
    assert 1.4 < standing_height(rest) < 1.9
    # z up, facing +x: head above pelvis, left hip on +y, toes ahead of the ankles at rest.
    r = {p: rest.part(p)[0] for p in BODY_PARTS}
    assert r["head"][2] - r["pelvis"][2] > 0.3
    assert r["left_hip"][1] - r["right_hip"][1] > 0.1
    assert r["left_toe"][0] - r["left_ankle"][0] > 0.05
    # Feet on the floor: the lowest foot joint of the standing frames lies within 0..6 cm of z = 0
    # (81_14 starts with the feet on a ledge and ends standing on the floor).
    feet = np.stack(
        [m.part(p)[:, 2] for p in ("left_ankle", "right_ankle", "left_toe", "right_toe")], axis=1
    ).min(axis=1)
    standing = feet[-1] if "81_14" in name else feet[0]
    assert -0.01 < standing < 0.065
    assert feet.min() > -0.01


def test_cmu_conventions():
    walk = read_bvh(_cmu_dir() / CMU_FILES[0]).joint_names
    run = read_bvh(_cmu_dir() / CMU_FILES[1]).joint_names
    assert detect_convention(walk) == "motionbuilder"
    assert detect_convention(run) == "3dsmax"
    # MotionBuilder's LeftShoulder is the clavicle; 3ds Max's is the shoulder joint.
    assert map_body_parts(walk)["left_shoulder"] == "LeftArm"
    assert map_body_parts(run)["left_shoulder"] == "LeftShoulder"
    assert map_body_parts(run)["left_hand"] == "LeftWrist"


@pytest.mark.parametrize(
    "names, convention",
    [
        (
            [
                f"mixamorig:{n}"
                for n in (
                    "Hips",
                    "Spine",
                    "Spine1",
                    "Spine2",
                    "Neck",
                    "Head",
                    "LeftShoulder",
                    "LeftArm",
                    "LeftForeArm",
                    "LeftHand",
                    "RightShoulder",
                    "RightArm",
                    "RightForeArm",
                    "RightHand",
                    "LeftUpLeg",
                    "LeftLeg",
                    "LeftFoot",
                    "LeftToeBase",
                    "RightUpLeg",
                    "RightLeg",
                    "RightFoot",
                    "RightToeBase",
                )
            ],
            "motionbuilder",
        ),
        (
            [
                "Hips",
                "Spine",
                "Spine1",
                "Spine2",
                "Neck",
                "Head",
                "LeftArm",
                "LeftForeArm",
                "LeftHand",
                "RightArm",
                "RightForeArm",
                "RightHand",
                "LeftUpLeg",
                "LeftLeg",
                "LeftFoot",
                "LeftToe",
                "RightUpLeg",
                "RightLeg",
                "RightFoot",
                "RightToe",
            ],
            "motionbuilder",
        ),  # LAFAN1
        (
            [
                "pelvis",
                "left_hip",
                "right_hip",
                "spine1",
                "left_knee",
                "right_knee",
                "spine2",
                "left_ankle",
                "right_ankle",
                "spine3",
                "left_foot",
                "right_foot",
                "neck",
                "left_collar",
                "right_collar",
                "head",
                "left_shoulder",
                "right_shoulder",
                "left_elbow",
                "right_elbow",
                "left_wrist",
                "right_wrist",
            ],
            "smpl",
        ),
        (
            [
                "spine",
                "spine.001",
                "spine.002",
                "spine.003",
                "spine.004",
                "spine.005",
                "spine.006",
                "shoulder.L",
                "upper_arm.L",
                "forearm.L",
                "hand.L",
                "shoulder.R",
                "upper_arm.R",
                "forearm.R",
                "hand.R",
                "thigh.L",
                "shin.L",
                "foot.L",
                "toe.L",
                "thigh.R",
                "shin.R",
                "foot.R",
                "toe.R",
            ],
            "rigify",
        ),
    ],
)
def test_conventions_map_every_part(names, convention):
    assert detect_convention(names) == convention
    parts = map_body_parts(names)
    assert set(parts) == set(BODY_PARTS)
    if convention == "smpl":
        assert parts["left_toe"] == "left_foot" and parts["left_ankle"] == "left_ankle"
    if convention == "motionbuilder":
        assert parts["left_ankle"].endswith("LeftFoot")


def test_climbing_mocap_names_map_like_the_loader():
    from meshmimic_envs.human.mocap import MOCAP53_JOINTS, MOCAP53_PARTS

    assert detect_convention(MOCAP53_JOINTS) == "motionbuilder"
    assert map_body_parts(MOCAP53_JOINTS) == MOCAP53_PARTS


def test_unmapped_part_lists_joints():
    names = [
        "Hips",
        "Spine1",
        "Head",
        "LeftArm",
        "LeftForeArm",
        "LeftHand",
        "RightArm",
        "RightForeArm",
        "RightHand",
        "LeftUpLeg",
        "LeftFoot",
        "LeftToeBase",
        "RightUpLeg",
        "RightLeg",
        "RightFoot",
        "RightToeBase",
    ]
    with pytest.raises(
        NameNotFound, match=r"body part 'left_knee'.*LeftLeg.*valid choices: Hips, "
    ):
        map_body_parts(names, where="x.bvh")
    assert map_body_parts(names, overrides={"left_knee": "LeftFoot"})["left_knee"] == "LeftFoot"
    with pytest.raises(NameNotFound, match="skeleton convention 'bogus'.*motionbuilder"):
        map_body_parts(names, convention="bogus")


def test_load_small_strict_raises(tmp_path):
    path = _write(tmp_path, SMALL.format(n=1, rows=FRAMES[0]))
    with pytest.raises(NameNotFound, match=r"small\.bvh.*valid choices: Hips, LeftUpLeg"):
        load_bvh(path)


def _bad(tmp_path, text):
    path = _write(tmp_path, text, "bad.bvh")
    return path, re.escape(str(path))


def test_missing_motion(tmp_path):
    text = SMALL.format(n=1, rows="").split("MOTION")[0]
    path, where = _bad(tmp_path, text)
    with pytest.raises(InvalidMotion, match=where + r": line \d+: the MOTION section is missing"):
        load_bvh(path)


def test_wrong_channel_count(tmp_path):
    rows = FRAMES[0] + "\n" + FRAMES[1].rsplit(" ", 1)[0]
    path, where = _bad(tmp_path, SMALL.format(n=2, rows=rows))
    with pytest.raises(
        InvalidMotion, match=where + r": line 25: frame 1 has 11 values, expected 12"
    ):
        load_bvh(path)


def test_nan_value(tmp_path):
    path, where = _bad(tmp_path, SMALL.format(n=1, rows="0 90 0 0 0 0 0 0 0 0 nan 0"))
    with pytest.raises(
        InvalidMotion, match=where + r": line 24: frame 0 field LeftLeg.Xrotation is not"
    ):
        load_bvh(path)


def test_frame_count_and_syntax(tmp_path):
    path, where = _bad(tmp_path, SMALL.format(n=3, rows=FRAMES[0]))
    with pytest.raises(InvalidMotion, match=where + r".*1 frame lines but Frames: 3"):
        load_bvh(path)
    path, where = _bad(
        tmp_path, SMALL.format(n=1, rows=FRAMES[0]).replace("Xrotation", "Wrotation", 1)
    )
    with pytest.raises(InvalidMotion, match=where + r": line 5: .*unknown channel 'Wrotation'"):
        load_bvh(path)
    path, where = _bad(
        tmp_path, SMALL.format(n=1, rows=FRAMES[0]).replace("OFFSET 10 0 0", "OFFSET 10 0")
    )
    with pytest.raises(
        InvalidMotion, match=where + r": line 9: OFFSET z of 'LeftUpLeg' is not a number"
    ):
        load_bvh(path)
    path, where = _bad(
        tmp_path, SMALL.format(n=1, rows=FRAMES[0]).replace("Frame Time: 0.01", "Frame Time: 0")
    )
    with pytest.raises(InvalidMotion, match=where + r": line 23: Frame Time must be > 0"):
        load_bvh(path)


# A Mixamo-named T-pose skeleton in cm, Y up, facing +Z (x = the character's left).
_RIG = [  # name, parent, offset (x, y, z) cm in the Y-up file
    ("Hips", None, (0, 95, 0)),
    ("Spine", "Hips", (0, 10, 0)),
    ("Spine1", "Spine", (0, 15, 0)),
    ("Spine2", "Spine1", (0, 15, 0)),
    ("Neck", "Spine2", (0, 15, 0)),
    ("Head", "Neck", (0, 10, 0)),
    ("LeftArm", "Spine2", (18, 10, 0)),
    ("LeftForeArm", "LeftArm", (30, 0, 0)),
    ("LeftHand", "LeftForeArm", (26, 0, 0)),
    ("RightArm", "Spine2", (-18, 10, 0)),
    ("RightForeArm", "RightArm", (-30, 0, 0)),
    ("RightHand", "RightForeArm", (-26, 0, 0)),
    ("LeftUpLeg", "Hips", (9, -5, 0)),
    ("LeftLeg", "LeftUpLeg", (0, -42, 0)),
    ("LeftFoot", "LeftLeg", (0, -42, 0)),
    ("LeftToeBase", "LeftFoot", (0, -4, 13)),
    ("RightUpLeg", "Hips", (-9, -5, 0)),
    ("RightLeg", "RightUpLeg", (0, -42, 0)),
    ("RightFoot", "RightLeg", (0, -42, 0)),
    ("RightToeBase", "RightFoot", (0, -4, 13)),
]


def _rig_bvh(to_file, rows, root_channels, joint_channels, prefix="mixamorig:"):
    """BVH text of _RIG with offsets mapped by ``to_file`` (a proper rotation of the Y-up file)."""
    lines = ["HIERARCHY"]

    def emit(name, depth):
        pad = "  " * depth
        parent = next(p for n, p, _ in _RIG if n == name)
        off = to_file(np.array(next(o for n, _, o in _RIG if n == name), float))
        kind = "ROOT" if parent is None else "JOINT"
        chans = root_channels if parent is None else joint_channels
        lines.extend(
            [
                f"{pad}{kind} {prefix}{name}",
                f"{pad}{{",
                f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}",
                f"{pad}  CHANNELS {len(chans)} {' '.join(chans)}",
            ]
        )
        children = [n for n, p, _ in _RIG if p == name]
        for child in children:
            emit(child, depth + 1)
        if not children:
            end = to_file(np.array([0.0, 5.0, 0.0]))
            lines.extend(
                [
                    f"{pad}  End Site",
                    f"{pad}  {{",
                    f"{pad}    OFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}",
                    f"{pad}  }}",
                ]
            )
        lines.append(f"{pad}}}")

    emit("Hips", 0)
    lines += ["MOTION", f"Frames: {len(rows)}", "Frame Time: 0.008333"]
    lines += [" ".join(f"{v:.6f}" for v in r) for r in rows]
    return "\n".join(lines) + "\n"


def test_z_up_mixamo_cm_file_matches_y_up(tmp_path):
    """The same rig and motion written Y up and Z up (Blender: facing -Y) load to the same world
    positions with auto-detected up axis and unit (cm), facing +x with the left hip on +y."""
    n_rot = len(_RIG)
    rng = np.random.default_rng(3)
    yaw = rng.uniform(-30, 30, size=4)  # root turn about the up axis, deg
    knee = rng.uniform(0, 60, size=4)  # left knee about the file's x axis, deg
    trans = np.stack(
        [rng.uniform(-50, 50, 4), 95 + rng.uniform(-5, 5, 4), rng.uniform(0, 100, 4)], 1
    )
    y_rows, z_rows = [], []
    knee_idx = [n for n, _, _ in _RIG].index("LeftLeg")
    for k in range(4):
        rot_y = np.zeros((n_rot, 3))  # Y-up file: channels Zrotation Xrotation Yrotation
        rot_y[0, 2] = yaw[k]
        rot_y[knee_idx, 1] = knee[k]
        y_rows.append(np.concatenate([trans[k], rot_y.ravel()]))
        # Z-up file = Rx(+90) of the Y-up one: (x, y, z) -> (x, -z, y); Ry(a) -> Rz(a), Rx stays.
        rot_z = np.zeros((n_rot, 3))  # channels Zrotation Xrotation Yrotation
        rot_z[0, 0] = yaw[k]
        rot_z[knee_idx, 1] = knee[k]
        t = trans[k]
        z_rows.append(np.concatenate([[t[0], -t[2], t[1]], rot_z.ravel()]))
    chans = ["Zrotation", "Xrotation", "Yrotation"]
    pos = ["Xposition", "Yposition", "Zposition"]
    y_file = _write(tmp_path, _rig_bvh(lambda o: o, y_rows, pos + chans, chans), "y_up.bvh")
    z_file = _write(
        tmp_path,
        _rig_bvh(lambda o: np.array([o[0], -o[2], o[1]]), z_rows, pos + chans, chans),
        "z_up.bvh",
    )
    my, mz = load_bvh(y_file), load_bvh(z_file)
    assert "[cm]" in my.source and "up y" in my.source and "up z" in mz.source
    assert my.fps == pytest.approx(120.0, abs=0.01)
    np.testing.assert_allclose(mz.positions, my.positions, atol=1e-6)
    rest = load_bvh(y_file, rest_pose=True)
    r = {p: rest.part(p)[0] for p in BODY_PARTS}
    assert r["left_hip"][1] > r["right_hip"][1] + 0.15  # left on +y
    assert r["left_toe"][0] > r["left_ankle"][0] + 0.1  # facing +x
    assert r["head"][2] == pytest.approx(0.95 + 0.65, abs=1e-9)  # 95 + 10 + 15 + 15 + 15 + 10 cm
    assert rest.parts["left_ankle"] == "mixamorig:LeftFoot"
