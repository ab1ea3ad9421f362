"""The robot readout of the tracking env: MuJoCo frame and joint sensors that evaluate every robot
quantity the MDP terms read, once at the end of a control step, into one block of ``sensordata``.

Why sensors: MuJoCo's sensor loop fills the ~490 numbers below in about 2.5 us of C, where NumPy
needs some twenty small calls (gathers of the tracked bodies, the velocity shift to the body
origins, the torso-frame products) of 1-3 us each right after a step. The block's order lets the
env subtract one contiguous slice from a per-frame reference row (:data:`DIFFERENCE_BLOCKS`) and
read the floats of its 3- and 4-vector maths with one ``tolist`` (:data:`SCALAR_BLOCKS`).

Layout of the block (``READOUT_BLOCKS``, in order; ``B`` tracked bodies, ``E`` end effectors, ``J``
joints; world frame ``_w``, robot torso frame ``_b``; quaternions wxyz):

==================  ========  ============================================================
block               size      sensor
==================  ========  ============================================================
``anchor_pos_w``    3         ``framepos`` of the torso (anchor) body frame
``anchor_quat_w``   4         ``framequat`` of the torso
``anchor_axes_w``   9         ``framexaxis``, ``frameyaxis``, ``framezaxis``: columns of ``R_a``
``root_axes_w``     9         the same for the pelvis (root) body
``ee_pos_w``        E x 3     ``framepos`` of each end effector
``joint_pos_limit`` J         ``jointpos`` again (one subtract then gives both ``q^ref - q`` and
                              the soft-limit middle ``m - q``)
``joint_pos``       J         ``jointpos`` (rad)
``joint_vel``       J         ``jointvel`` (rad/s)
``body_pos_w``      B x 3     ``framepos`` of each tracked body frame
``body_lin_vel_w``  B x 3     ``framelinvel``: velocity of the body origin (m/s)
``body_ang_vel_w``  B x 3     ``frameangvel`` (rad/s)
``body_quat_w2``    B x 8     ``framequat``, twice per body (so that one flat product with the
                              reference's ``(q^ref_b, k q^ref_b)`` gives both dot products)
``body_pos_b``      B x 3     ``framepos`` relative to the torso: ``R_a^T (p_b - p_a)``
``body_axes_b``     B x 6     ``framexaxis``, ``frameyaxis`` relative to the torso: columns 0 and 1
                              of ``R_a^T R_b`` (per body: x then y)
``contact_found``   C x 4     ``contact`` sensor of each counted body (its own geoms against
                              anything): the number of contacts found, then the net force (3)
==================  ========  ============================================================

The contact sensors ask for the force only so that MuJoCo evaluates them in the acceleration stage
(``mj_sensorAcc``, inside ``mj_step2``), i.e. on the contacts of the physics step *before* its
integration; with ``found`` alone they would run in the position stage of the next forward half.
``Readout.views["contact_found"]`` holds the ``found`` entries only (a strided view).

The sensors are pure readouts (no effect on the dynamics). The env keeps MuJoCo's sensor stage off
during the physics substeps (``mjDSBL_SENSOR``) and evaluates all sensors once after the control
step's kinematics, so the substeps cost what they cost without sensors."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from meshmimic_envs.errors import InvalidConfig, NameNotFound

SENSOR_PREFIX = "meshmimic_readout/"
"""Name prefix of the readout sensors in the compiled model."""

_S, _XBODY, _JOINT = mujoco.mjtSensor, mujoco.mjtObj.mjOBJ_XBODY, mujoco.mjtObj.mjOBJ_JOINT

READOUT_BLOCKS = (
    "anchor_pos_w",
    "anchor_quat_w",
    "anchor_axes_w",
    "root_axes_w",
    "ee_pos_w",
    "joint_pos_limit",
    "joint_pos",
    "joint_vel",
    "body_pos_w",
    "body_lin_vel_w",
    "body_ang_vel_w",
    "body_quat_w2",
    "body_pos_b",
    "body_axes_b",
    "contact_found",
)
"""The blocks of the readout, in ``sensordata`` order."""

SCALAR_BLOCKS = ("anchor_pos_w", "anchor_quat_w", "anchor_axes_w", "root_axes_w", "ee_pos_w")
"""The leading blocks read as Python floats each step (one ``tolist``)."""

ERROR_BLOCKS = ("joint_pos", "joint_vel", "body_pos_w", "body_lin_vel_w", "body_ang_vel_w")
"""The robot side of the tracking-error vector, in this order (contiguous)."""

DIFFERENCE_BLOCKS = ("joint_pos_limit", *ERROR_BLOCKS)
"""The blocks the env subtracts from a per-frame reference row in one call (contiguous)."""


@dataclass(frozen=True, kw_only=True)
class ReadoutSpec:
    """What the readout measures (MuJoCo names with the robot's prefix)."""

    anchor_body: str
    """The torso body the ``_b`` blocks are expressed in."""
    root_body: str
    """The pelvis body (of ``root_axes_w``)."""
    tracked_bodies: tuple[str, ...]
    """Bodies of the ``body_*`` blocks, in order."""
    end_effectors: tuple[str, ...]
    """Bodies of ``ee_pos_w``, in order."""
    joints: tuple[str, ...]
    """Joints of ``joint_pos`` and ``joint_vel``, in order."""
    contact_bodies: tuple[str, ...] = ()
    """Bodies of ``contact_found`` (the env's undesired-contact bodies), in order."""


def _sensors(spec: ReadoutSpec) -> list[tuple[str, int, str, int, str | None]]:
    """``(block, sensor type, object name, dimension, reference body or None)`` in block order."""
    a, ref = spec.anchor_body, spec.anchor_body
    axes = (_S.mjSENS_FRAMEXAXIS, _S.mjSENS_FRAMEYAXIS, _S.mjSENS_FRAMEZAXIS)
    rows: dict[str, list] = {b: [] for b in READOUT_BLOCKS}
    rows["anchor_pos_w"] = [(_S.mjSENS_FRAMEPOS, a, 3, None)]
    rows["anchor_quat_w"] = [(_S.mjSENS_FRAMEQUAT, a, 4, None)]
    rows["anchor_axes_w"] = [(t, a, 3, None) for t in axes]
    rows["root_axes_w"] = [(t, spec.root_body, 3, None) for t in axes]
    rows["ee_pos_w"] = [(_S.mjSENS_FRAMEPOS, b, 3, None) for b in spec.end_effectors]
    rows["joint_pos_limit"] = [(_S.mjSENS_JOINTPOS, j, 1, None) for j in spec.joints]
    rows["joint_pos"] = [(_S.mjSENS_JOINTPOS, j, 1, None) for j in spec.joints]
    rows["joint_vel"] = [(_S.mjSENS_JOINTVEL, j, 1, None) for j in spec.joints]
    for block, kind in (
        ("body_pos_w", _S.mjSENS_FRAMEPOS),
        ("body_lin_vel_w", _S.mjSENS_FRAMELINVEL),
        ("body_ang_vel_w", _S.mjSENS_FRAMEANGVEL),
    ):
        rows[block] = [(kind, b, 3, None) for b in spec.tracked_bodies]
    rows["body_quat_w2"] = [
        (_S.mjSENS_FRAMEQUAT, b, 4, None) for b in spec.tracked_bodies for _ in range(2)
    ]
    rows["body_pos_b"] = [(_S.mjSENS_FRAMEPOS, b, 3, ref) for b in spec.tracked_bodies]
    rows["body_axes_b"] = [
        (t, b, 3, ref)
        for b in spec.tracked_bodies
        for t in (_S.mjSENS_FRAMEXAXIS, _S.mjSENS_FRAMEYAXIS)
    ]
    rows["contact_found"] = [(_S.mjSENS_CONTACT, b, 4, None) for b in spec.contact_bodies]
    return [(block, *row) for block in READOUT_BLOCKS for row in rows[block]]


_CONTACT_DATA = (1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)) | (
    1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE)
)
"""``intprm[0]`` of the contact sensors: found and force (force: the acceleration stage)."""


def add_readout_sensors(mj_spec: mujoco.MjSpec, spec: ReadoutSpec) -> None:
    """Append the readout sensors to ``mj_spec`` (before ``compile``), named
    ``meshmimic_readout/<block>/<i>``.

    Raises:
        NameNotFound: a body or joint of ``spec`` is not in ``mj_spec``."""
    bodies = [b.name for b in mj_spec.bodies]
    joints = [j.name for j in mj_spec.joints]
    for name in (
        spec.anchor_body,
        spec.root_body,
        *spec.tracked_bodies,
        *spec.end_effectors,
        *spec.contact_bodies,
    ):
        if name not in bodies:
            raise NameNotFound("body", name, bodies, where="the env's model")
    for name in spec.joints:
        if name not in joints:
            raise NameNotFound("joint", name, joints, where="the env's model")
    for i, (block, kind, obj, _, ref) in enumerate(_sensors(spec)):
        joint = kind in (_S.mjSENS_JOINTPOS, _S.mjSENS_JOINTVEL)
        kw = {} if ref is None else {"reftype": _XBODY, "refname": ref}
        if kind == _S.mjSENS_CONTACT:  # a body's own geoms (mjOBJ_XBODY would be its subtree)
            objtype = mujoco.mjtObj.mjOBJ_BODY
        else:
            objtype = _JOINT if joint else _XBODY
        sensor = mj_spec.add_sensor(
            name=f"{SENSOR_PREFIX}{block}/{i}", type=kind, objtype=objtype, objname=obj, **kw
        )
        if kind == _S.mjSENS_CONTACT:  # one slot, no reduction: found = number of contacts
            sensor.intprm[0], sensor.intprm[1], sensor.intprm[2] = _CONTACT_DATA, 0, 1


class Readout:
    """Views of the readout block of ``data.sensordata`` (always the last evaluated values).

    ``views[block]`` is a view shaped ``(n, 3)``, ``(n, 4)`` or ``(B, 6)`` as in the module table
    (flat for the ``anchor_*`` and ``joint_*`` blocks); ``scalars`` the leading
    :data:`SCALAR_BLOCKS` (flat), ``differences`` the :data:`DIFFERENCE_BLOCKS` (flat,
    contiguous); ``offsets[block]`` each block's start in the readout, ``difference_offsets``
    in ``differences``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, spec: ReadoutSpec):
        rows = _sensors(spec)
        first = model.sensor(f"{SENSOR_PREFIX}{rows[0][0]}/0").id
        ids = np.arange(first, first + len(rows))
        dims = np.array([r[3] for r in rows])
        adr = model.sensor_adr[ids]
        if not (
            np.array_equal(model.sensor_dim[ids], dims)
            and np.array_equal(adr, adr[0] + np.concatenate([[0], np.cumsum(dims)[:-1]]))
        ):
            raise InvalidConfig("the readout sensors are not one contiguous block of sensordata")
        start = int(adr[0])
        block = data.sensordata[start : start + int(dims.sum())]  # a view: MuJoCo never moves it
        sizes = {b: 0 for b in READOUT_BLOCKS}
        for r in rows:
            sizes[r[0]] += r[3]
        self.views: dict[str, np.ndarray] = {}
        self.offsets: dict[str, int] = {}
        at = 0
        for b in READOUT_BLOCKS:
            v = block[at : at + sizes[b]]
            if b.startswith("anchor_") or b.startswith("joint_"):
                self.views[b] = v
            elif b == "body_axes_b":
                self.views[b] = v.reshape(-1, 6)
            elif b == "body_quat_w2":
                self.views[b] = v.reshape(-1, 2, 4)
            elif b == "contact_found":
                self.views[b] = v[::4]  # found of each body (then its force, 3)
            else:
                self.views[b] = v.reshape(-1, 3)
            self.offsets[b] = at
            at += sizes[b]
        self.block = block
        n_scalar = sum(sizes[b] for b in SCALAR_BLOCKS)
        self.scalars = block[:n_scalar]
        d0 = self.offsets[DIFFERENCE_BLOCKS[0]]
        self.differences = block[d0 : d0 + sum(sizes[b] for b in DIFFERENCE_BLOCKS)]
        self.difference_offsets = {b: self.offsets[b] - d0 for b in DIFFERENCE_BLOCKS}
        self.sizes = sizes
