"""The Unitree G1 (29 DoF): joint order, default pose, limits, motors, PD gains and tracked bodies.

The MJCF comes from mjlab 1.6.0 (fetched by :func:`meshmimic_envs.assets.resolve`); it carries no
armature and no actuators, so this module adds them. Gains follow the BeyondMimic recipe: with the
reflected motor inertia ``a`` (armature) of each joint, natural frequency ``w = 2*pi*10`` rad/s and
damping ratio ``zeta = 2``::

    kp = a * w**2,   kd = 2 * zeta * a * w,   action_scale = 0.25 * effort_limit / kp

and the armature of a two-stage planetary drive with rotor inertias ``(I1, I2, I3)`` and stage gears
``(1, g2, g3)`` is ``a = I1 * (g2*g3)**2 + I2 * g3**2 + I3`` (Unitree motor figures). Nothing here
is typed in from the published gains: a test compares the computed values with them.

Units: radians, rad/s, N m, kg m^2, seconds. Quaternions are wxyz (MuJoCo).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from meshmimic_envs.assets import resolve
from meshmimic_envs.errors import MeshMimicError, NameNotFound


@dataclass(frozen=True, kw_only=True)
class Motor:
    """A Unitree joint motor (rotor + two-stage planetary gearbox)."""

    name: str
    """Unitree motor designation."""
    rotor_inertia: tuple[float, float, float]
    """Inertias of the rotor and the two planet stages, kg m^2."""
    gears: tuple[float, float, float]
    """Gear ratios of the three stages (the first is 1)."""
    effort_limit: float
    """Peak torque at the joint, N m."""
    velocity_limit: float
    """Peak joint speed, rad/s."""
    count: int = 1
    """Motors acting on the joint (2 for the parallel-linkage ankles and waist roll/pitch)."""

    @property
    def armature(self) -> float:
        """Reflected rotor inertia at the joint, kg m^2: ``count * (I1 (g2 g3)^2 + I2 g3^2 +
        I3)``."""
        (i1, i2, i3), (_, g2, g3) = self.rotor_inertia, self.gears
        return self.count * (i1 * (g2 * g3) ** 2 + i2 * g3**2 + i3)


_M5020 = Motor(
    name="5020",
    rotor_inertia=(0.139e-4, 0.017e-4, 0.169e-4),
    gears=(1, 1 + 46 / 18, 1 + 56 / 16),
    effort_limit=25.0,
    velocity_limit=37.0,
)
_M7520_14 = Motor(
    name="7520-14",
    rotor_inertia=(0.489e-4, 0.098e-4, 0.533e-4),
    gears=(1, 4.5, 1 + 48 / 22),
    effort_limit=88.0,
    velocity_limit=32.0,
)
_M7520_22 = Motor(
    name="7520-22",
    rotor_inertia=(0.489e-4, 0.109e-4, 0.738e-4),
    gears=(1, 4.5, 5),
    effort_limit=139.0,
    velocity_limit=20.0,
)
_M4010 = Motor(
    name="4010",
    rotor_inertia=(0.068e-4, 0.0, 0.0),
    gears=(1, 5, 5),
    effort_limit=5.0,
    velocity_limit=22.0,
)
_M5020x2 = Motor(
    name="2x5020",
    rotor_inertia=_M5020.rotor_inertia,
    gears=_M5020.gears,
    effort_limit=50.0,
    velocity_limit=37.0,
    count=2,
)

JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)  # MuJoCo model order (depth-first over the MJCF tree)
"""The 29 actuated joints in MuJoCo model order."""


def _motor_of(joint: str) -> Motor:
    j = joint.removeprefix("left_").removeprefix("right_").removesuffix("_joint")
    if j in ("hip_pitch", "hip_yaw", "waist_yaw"):
        return _M7520_14
    if j in ("hip_roll", "knee"):
        return _M7520_22
    if j in ("ankle_pitch", "ankle_roll", "waist_roll", "waist_pitch"):
        return _M5020x2
    if j in ("wrist_pitch", "wrist_yaw"):
        return _M4010
    return _M5020  # shoulders, elbows, wrist roll


MOTORS: dict[str, Motor] = {j: _motor_of(j) for j in JOINT_NAMES}
"""Joint name -> motor."""

NATURAL_FREQ = 10.0 * 2.0 * math.pi
"""PD natural frequency w, rad/s (BeyondMimic: 10 Hz)."""
DAMPING_RATIO = 2.0
"""PD damping ratio zeta (BeyondMimic: 2, over-damped)."""

ARMATURE = np.array([MOTORS[j].armature for j in JOINT_NAMES])  # (29,) kg m^2
EFFORT_LIMIT = np.array([MOTORS[j].effort_limit for j in JOINT_NAMES])  # (29,) N m
VELOCITY_LIMIT = np.array([MOTORS[j].velocity_limit for j in JOINT_NAMES])  # (29,) rad/s
KP = ARMATURE * NATURAL_FREQ**2  # (29,) N m / rad
KD = 2.0 * DAMPING_RATIO * ARMATURE * NATURAL_FREQ  # (29,) N m s / rad
ACTION_SCALE = 0.25 * EFFORT_LIMIT / KP  # (29,) rad per unit action

_STANCE = {
    "left_hip_pitch_joint": -0.312,
    "right_hip_pitch_joint": -0.312,
    "left_knee_joint": 0.669,
    "right_knee_joint": 0.669,
    "left_ankle_pitch_joint": -0.363,
    "right_ankle_pitch_joint": -0.363,
    "left_elbow_joint": 0.6,
    "right_elbow_joint": 0.6,
    "left_shoulder_pitch_joint": 0.2,
    "right_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.2,
    "right_shoulder_roll_joint": -0.2,
}
DEFAULT_JOINT_POS = np.array(
    [_STANCE.get(j, 0.0) for j in JOINT_NAMES]
)  # (29,) rad, knees-bent stance
DEFAULT_ROOT_HEIGHT = 0.76
"""Pelvis height of the default stance, m."""

ROOT_BODY = "pelvis"
ANCHOR_BODY = "torso_link"
"""The body whose pose the tracking MDP is anchored to."""
TRACKED_BODIES: tuple[str, ...] = (
    "pelvis",
    "left_hip_roll_link",
    "left_knee_link",
    "left_ankle_roll_link",
    "right_hip_roll_link",
    "right_knee_link",
    "right_ankle_roll_link",
    "torso_link",
    "left_shoulder_roll_link",
    "left_elbow_link",
    "left_wrist_yaw_link",
    "right_shoulder_roll_link",
    "right_elbow_link",
    "right_wrist_yaw_link",
)
"""The 14 bodies whose poses the tracking rewards compare (BeyondMimic's set)."""
FEET: tuple[str, ...] = ("left_ankle_roll_link", "right_ankle_roll_link")
HANDS: tuple[str, ...] = ("left_wrist_yaw_link", "right_wrist_yaw_link")
END_EFFECTORS: tuple[str, ...] = FEET + HANDS
"""Bodies whose height errors terminate an episode and whose contacts the clip labels."""
CONTACT_NAMES: tuple[str, ...] = ("left_foot", "right_foot", "left_hand", "right_hand")
"""Order of the columns of a clip's ``contacts``."""

FOOT_FRICTION = 0.6


def joint_index(name: str) -> int:
    """Index of joint ``name`` in :data:`JOINT_NAMES`."""
    try:
        return JOINT_NAMES.index(name)
    except ValueError:
        raise NameNotFound("G1 joint", name, JOINT_NAMES) from None


def mjcf_path() -> Path:
    """Path of the fetched mjlab ``g1.xml`` (its meshes lie in ``assets/`` beside it)."""

    return resolve("g1") / "g1.xml"


def g1_spec(*, actuators: bool = True) -> mujoco.MjSpec:
    """The G1 as an ``MjSpec`` with armature, joint limits, contact settings and (optionally) PD
    actuators.

    Adds per joint: ``armature``, ``actuatorfrcrange = +-effort_limit``; per actuator a position
    servo with ``kp`` and ``kv = kd`` (force clamped to the effort limit). Foot capsules get condim
    3, priority 1 and friction 0.6; the other collision geoms condim 1. Physics options: 5 ms
    timestep, implicitfast, Newton (10 iterations, 20 line-search), pyramidal cone.
    """
    spec = mujoco.MjSpec.from_file(str(mjcf_path()))
    spec.option.timestep = 0.005
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.iterations = 10
    spec.option.ls_iterations = 20
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    for i, name in enumerate(JOINT_NAMES):
        joint = spec.joint(name)
        joint.armature = float(ARMATURE[i])
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = [-EFFORT_LIMIT[i], EFFORT_LIMIT[i]]
        if actuators:
            act = spec.add_actuator(
                name=name.removesuffix("_joint"), target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT
            )
            act.set_to_position(kp=float(KP[i]), kv=float(KD[i]))
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-EFFORT_LIMIT[i], EFFORT_LIMIT[i]]
    for geom in spec.geoms:
        if not geom.name.endswith("_collision"):
            continue
        if "_foot" in geom.name:
            geom.condim, geom.priority = 3, 1
            geom.friction = [FOOT_FRICTION, 0.005, 0.0001]
        else:
            geom.condim = 1
    return spec


@cache
def _compiled(actuators: bool) -> mujoco.MjModel:
    return g1_spec(actuators=actuators).compile()


def g1_model(*, actuators: bool = True) -> mujoco.MjModel:
    """A compiled G1 model (cached; copy it with ``copy.copy`` before changing it)."""
    return _compiled(actuators)


def default_qpos(model: mujoco.MjModel | None = None) -> np.ndarray:
    """``qpos`` (36,) of the default stance: root at (0, 0, 0.76), identity orientation (wxyz),
    joints."""
    q = np.zeros(7 + len(JOINT_NAMES))
    q[2], q[3] = DEFAULT_ROOT_HEIGHT, 1.0
    q[7:] = DEFAULT_JOINT_POS
    return q


def joint_limits(model: mujoco.MjModel | None = None) -> np.ndarray:
    """Joint position limits (29, 2) in rad, from the MJCF, in :data:`JOINT_NAMES` order.
    Without ``model`` they are read from the parsed MJCF: compiling the G1 (its meshes) for
    them would cost about 0.7 s of CPU, e.g. in every clip's validation."""
    if model is None:
        spec = g1_spec(actuators=False)
        scale = np.pi / 180.0 if spec.compiler.degree else 1.0
        return np.array([spec.joint(j).range for j in JOINT_NAMES]) * scale
    return np.array([model.joint(j).range for j in JOINT_NAMES])


def check_model_joint_order(model: mujoco.MjModel, prefix: str = "") -> None:
    """Raise if ``model``'s hinge joints (after the free joint) differ from :data:`JOINT_NAMES`."""
    names = [
        model.joint(i).name.removeprefix(prefix)
        for i in range(model.njnt)
        if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    if tuple(names) != JOINT_NAMES:
        raise MeshMimicError(
            f"G1 model joint order {names} differs from JOINT_NAMES {list(JOINT_NAMES)}"
        )
