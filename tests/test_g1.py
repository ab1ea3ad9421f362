"""The G1: joint order, computed gains against the published BeyondMimic figures, model settings."""

import mujoco
import numpy as np
import pytest

from meshmimic_envs.errors import NameNotFound
from meshmimic_envs.robots import g1

# (joint prefix) -> published (kp, kd, action scale) of BeyondMimic / mjlab for the G1
PUBLISHED = {
    ("hip_pitch", "hip_yaw", "waist_yaw"): (40.18, 2.56, 0.548),
    ("hip_roll", "knee"): (99.10, 6.31, 0.351),
    ("ankle_pitch", "ankle_roll", "waist_roll", "waist_pitch"): (28.50, 1.81, 0.439),
    ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll"): (
        14.25,
        0.91,
        0.439,
    ),
    ("wrist_pitch", "wrist_yaw"): (16.78, 1.07, 0.075),
}


def _published(joint):
    short = joint.removeprefix("left_").removeprefix("right_").removesuffix("_joint")
    for names, figures in PUBLISHED.items():
        if short in names:
            return figures
    raise AssertionError(joint)


def test_model_compiles_with_29_actuated_joints_in_order():
    model = g1.g1_model()
    assert model.nu == 29 and model.nq == 36 and model.nv == 35
    hinge = [
        model.joint(i).name
        for i in range(model.njnt)
        if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    assert tuple(hinge) == g1.JOINT_NAMES
    acts = [model.joint(model.actuator_trnid[a, 0]).name for a in range(model.nu)]
    assert tuple(acts) == g1.JOINT_NAMES
    g1.check_model_joint_order(model)


@pytest.mark.parametrize("joint", g1.JOINT_NAMES)
def test_gains_match_published(joint):
    i = g1.joint_index(joint)
    kp, kd, scale = _published(joint)
    assert g1.KP[i] == pytest.approx(kp, abs=0.006)
    assert g1.KD[i] == pytest.approx(kd, abs=0.006)
    assert g1.ACTION_SCALE[i] == pytest.approx(scale, abs=0.0006)


def test_armature_formula_known_answer():
    # 5020: 0.139e-4 * (3.5556 * 4.5)^2 + 0.017e-4 * 4.5^2 + 0.169e-4
    #     = 0.0035584 + 0.0000344 + 0.0000169
    assert g1.MOTORS["left_elbow_joint"].armature == pytest.approx(0.0036097, rel=1e-4)
    assert g1.MOTORS["left_ankle_pitch_joint"].armature == pytest.approx(2 * 0.0036097, rel=1e-4)


def test_model_carries_armature_gains_limits_and_contact_settings():
    model = g1.g1_model()
    for i, name in enumerate(g1.JOINT_NAMES):
        j = model.joint(name)
        assert model.dof_armature[j.dofadr[0]] == pytest.approx(g1.ARMATURE[i])
        a = model.actuator(name.removesuffix("_joint"))
        assert a.gainprm[0] == pytest.approx(g1.KP[i])
        assert -a.biasprm[2] == pytest.approx(g1.KD[i])
        assert a.forcerange[1] == pytest.approx(g1.EFFORT_LIMIT[i])
    assert model.opt.timestep == 0.005
    foot = model.geom("left_foot3_collision")
    assert foot.condim[0] == 3 and foot.priority[0] == 1 and foot.friction[0] == pytest.approx(0.6)
    assert model.geom("torso_collision").condim[0] == 1
    lim = g1.joint_limits()
    assert lim.shape == (29, 2) and np.all(lim[:, 0] < lim[:, 1])
    assert np.all((g1.DEFAULT_JOINT_POS >= lim[:, 0]) & (g1.DEFAULT_JOINT_POS <= lim[:, 1]))


def test_tracked_bodies_exist_and_default_stance_feet_touch_floor():
    model = g1.g1_model()
    assert len(g1.TRACKED_BODIES) == 14 and g1.ANCHOR_BODY in g1.TRACKED_BODIES
    for b in g1.TRACKED_BODIES + g1.END_EFFECTORS:
        model.body(b)
    data = mujoco.MjData(model)
    data.qpos[:] = g1.default_qpos()
    mujoco.mj_kinematics(model, data)
    # the lowest point of the foot capsules is about at z = 0 in the default stance
    zs = [data.geom_xpos[model.geom(f"left_foot{k}_collision").id][2] - 0.01 for k in range(1, 8)]
    assert min(zs) == pytest.approx(0.0, abs=0.03)


def test_unknown_joint_names_choices():
    with pytest.raises(NameNotFound, match="left_knee_joint"):
        g1.joint_index("left_knee")
