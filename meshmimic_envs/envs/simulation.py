"""The simulation part of the tracking env: one compiled ``MjModel`` that several robots' ``MjData``
step on.

A compiled model of a scene is about 71 MB (CB2; 50 MB of it the bounding-volume hierarchies of the
G1's visual meshes), an ``MjData`` about 16 MB. Robots share a model through a :class:`ModelSlot`.
Two things in the model belong to the robot being stepped, so a slot serves one robot at a time:
the randomised fields (friction of the robot's colliders and the torso's centre of mass, written
per episode, ``envs/randomization.py``), which each robot writes into the model before MuJoCo runs
it when another robot ran there last (:meth:`ModelSlot.bind`: 33 + 3 numbers), and the sensor
flag the step toggles around its last substep (``MjOption.disableflags``). The batched env
(``envs/vector.py``) gives each of its worker threads one slot, robot ``i`` the slot of worker
``i % threads``, so a worker steps its robots one after another on its model and no two threads
touch one model: ``threads`` models for any number of robots (2 x 71 MB on two cores, where each
robot held its own before). Each robot's floats are those of a robot alone on its model
(``tests/test_vector.py``)."""

from __future__ import annotations

import mujoco
import numpy as np

from meshmimic_envs.clips.resample import resample_clip
from meshmimic_envs.envs.readout import ReadoutSpec, add_readout_sensors
from meshmimic_envs.envs.reference import build_reference
from meshmimic_envs.envs.sampling import perturb_start_state
from meshmimic_envs.errors import InvalidClip, InvalidConfig
from meshmimic_envs.robots import g1
from meshmimic_envs.scenes import load_scene
from meshmimic_envs.terrain import compose_scene

ROBOT_PREFIX = "robot/"
"""Name prefix of the robot's bodies, joints and actuators in a composed scene."""


class ModelSlot:
    """A compiled model and the robot whose randomised fields it holds now (``owner``)."""

    __slots__ = ("model", "owner")

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.owner = None

    def bind(self, robot) -> None:
        """Make the model hold ``robot``'s randomised fields (``robot.randomizer.apply()``)."""
        robot.randomizer.apply()
        self.owner = robot


class Simulation:
    """The simulation part of :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv` (a mixin over
    its attributes): the scene's compiled model and this robot's ``MjData``, the model's indices
    of the robot, the control, pushes and substeps of a control step, resets of the physics
    state, and contact queries."""

    def _load_scene_parts(self) -> mujoco.MjModel:
        """The scene, its reference tables and the compiled model (robot, terrain, readout
        sensors) of ``self.cfg``."""
        cfg = self.cfg
        self.scene = load_scene(cfg.scene_dir if cfg.scene_dir is not None else cfg.scene)
        spec = compose_scene(self.scene.terrain, collision_dir=self.scene.collision_dir)
        self.dt = spec.option.timestep * cfg.decimation
        where = str(self.scene.folder or self.scene.name)
        clip = self._clip_at_control_rate(self.scene.clip, where)
        self.ref = build_reference(
            clip,
            tracked_bodies=cfg.tracked_bodies,
            anchor_body=cfg.anchor_body,
            history_steps=cfg.history_steps,
            future_steps=cfg.future_steps,
            where=where,
        )
        if self.ref.num_frames < 2:
            raise InvalidClip(
                f"{where}: the clip needs at least 2 frames, has {self.ref.num_frames}"
            )
        p = ROBOT_PREFIX if spec.body(ROBOT_PREFIX + g1.ROOT_BODY) is not None else ""
        root = spec.body(p + g1.ROOT_BODY)
        allowed = {p + b for b in cfg.allowed_contact_bodies}
        robot_bodies = [root.name] + [b.name for b in root.find_all(mujoco.mjtObj.mjOBJ_BODY)]
        self._readout_spec = ReadoutSpec(
            anchor_body=p + cfg.anchor_body,
            root_body=p + g1.ROOT_BODY,
            tracked_bodies=tuple(p + b for b in cfg.tracked_bodies),
            end_effectors=tuple(p + b for b in cfg.end_effectors),
            joints=tuple(p + j for j in g1.JOINT_NAMES),
            contact_bodies=tuple(b for b in robot_bodies if b not in allowed),
        )
        add_readout_sensors(spec, self._readout_spec)
        return spec.compile()

    def _clip_at_control_rate(self, clip, where):
        fps = 1.0 / self.dt
        if abs(clip.fps - fps) < 1e-6:
            return clip
        return resample_clip(clip, fps)

    def _index_model(self) -> None:
        m = self.model
        names = [m.body(i).name for i in range(m.nbody)]
        self.prefix = ROBOT_PREFIX if ROBOT_PREFIX + g1.ROOT_BODY in names else ""
        p = self.prefix
        g1.check_model_joint_order(m, p)
        self.root_body = m.body(p + g1.ROOT_BODY).id
        self.body_ids = np.array([m.body(p + b).id for b in self.cfg.tracked_bodies])
        root_jnt = m.body_jntadr[self.root_body]
        if m.jnt_type[root_jnt] != mujoco.mjtJoint.mjJNT_FREE:
            raise InvalidConfig(f"{p}{g1.ROOT_BODY} has no free joint")
        q0, v0 = m.jnt_qposadr[root_jnt], m.jnt_dofadr[root_jnt]
        qadr = np.array([m.jnt_qposadr[m.joint(p + j).id] for j in g1.JOINT_NAMES])
        vadr = np.array([m.jnt_dofadr[m.joint(p + j).id] for j in g1.JOINT_NAMES])
        if not (
            np.all(np.diff(qadr) == 1)
            and np.all(np.diff(vadr) == 1)
            and qadr[0] == q0 + 7
            and vadr[0] == v0 + 6
        ):
            raise InvalidConfig(
                "the robot's joints are not contiguous after its free joint in the model"
            )
        self.qpos_slice = slice(q0, q0 + 7 + len(qadr))  # root xyz, quat wxyz, joints
        self.qvel_slice = slice(v0, v0 + 6 + len(vadr))
        self.joint_qpos = slice(q0 + 7, q0 + 7 + len(qadr))
        self.joint_qvel = slice(v0 + 6, v0 + 6 + len(vadr))
        self.root_qvel = slice(v0, v0 + 6)
        act_joint = {m.joint(m.actuator_trnid[i, 0]).name.removeprefix(p): i for i in range(m.nu)}
        missing = [j for j in g1.JOINT_NAMES if j not in act_joint]
        if missing:
            raise InvalidConfig(f"the model has no actuators for {missing}")
        self.ctrl_index = np.array([act_joint[j] for j in g1.JOINT_NAMES])
        if np.array_equal(self.ctrl_index, np.arange(m.nu)):
            self.ctrl_index = slice(0, m.nu)
        robot = m.body_rootid == self.root_body  # (nbody,) bodies of the robot's tree
        self._geom_is_robot = robot[m.geom_bodyid]
        collides = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        self._robot_collision_geoms = np.flatnonzero(self._geom_is_robot & collides)
        allowed = {m.body(p + b).id for b in self.cfg.allowed_contact_bodies}
        self._undesired_body = robot.copy()
        self._undesired_body[list(allowed)] = False
        self._undesired_geom = self._undesired_body[m.geom_bodyid]  # (ngeom,) bool
        self._geom_bodyid = m.geom_bodyid

    def _bind_model(self) -> None:
        """Make the shared model hold this robot's randomised fields before MuJoCo runs it
        (``envs/simulation.py``; nothing to write when this robot ran there last)."""
        if self._slot.owner is not self:
            self._slot.bind(self)

    _RESET_STATE = mujoco.mjtState.mjSTATE_INTEGRATION

    def _reset_physics(self, frame: int, *, noise: bool) -> None:
        m, d = self.model, self.data
        reset = getattr(self, "_reset_state", None)
        if reset is None:  # the first reset: MuJoCo's, and its integration state kept
            mujoco.mj_resetData(m, d)
            reset = self._reset_state = np.empty(mujoco.mj_stateSize(m, self._RESET_STATE))
            mujoco.mj_getState(m, d, reset, self._RESET_STATE)
        else:  # the same state without clearing the whole 0.9 MB buffer (~130 us cold)
            mujoco.mj_setState(m, d, reset, self._RESET_STATE)
        qpos, qvel = self.ref.qpos[frame], self.ref.qvel[frame]
        if noise:
            qpos, qvel = perturb_start_state(
                qpos, qvel, self.cfg.sampling, self.np_random, self.joint_limits
            )
        d.qpos[self.qpos_slice] = qpos
        d.qvel[self.qvel_slice] = qvel
        d.ctrl[self.ctrl_index] = self.default_joint_pos
        self._forward()
        self.frame = int(frame)
        self._read_step()

    def _step_physics(self, action: np.ndarray) -> None:
        """The simulation half of :meth:`_step`: the control, a push, the physics, the next frame
        and the step kernel (MuJoCo and the kernel release the GIL: the batch runs this half of
        its robots on its threads, then their managers, :meth:`_evaluate`, together)."""
        self._physics_half(action)
        self._read_step()

    def _physics_half(self, action: np.ndarray) -> None:
        """:meth:`_step_physics` without the step kernel: the control, a push, the physics and the
        next frame (the fused path, :meth:`_mdp_step`, runs the kernel with the managers)."""
        if self._slot.owner is not self:  # another robot ran on the shared model last
            self._slot.bind(self)
        # in place: the compiled step (envs/robot_step.py) reaches these arrays by address
        np.copyto(self.prev_action, self.action)
        np.copyto(self.action, action)
        if self._action_offset is not None:  # residual: the equivalent q0-relative action
            self.action += self._action_offset[self.frame]
        if self._ctrl is not None:  # ctrl = q0 + scale * a, written in place
            np.multiply(self.action_scale, self.action, out=self._ctrl)
            self._ctrl += self.default_joint_pos
        else:
            ctrl = self.default_joint_pos + self.action_scale * self.action
            self.data.ctrl[self.ctrl_index] = ctrl
        # next_push_time is inf without randomisation
        if self.data.time >= self.randomizer.next_push_time and self.randomizer.maybe_push(
            self.data, self.np_random, self.root_qvel
        ):  # the velocity changed: redo the forward half of the first substep
            mujoco.mj_step1(self.model, self.data)
        self._advance()
        self.frame = min(self.frame + 1, self._last_frame)

    def _advance(self) -> None:
        """One control step of physics (``decimation`` substeps), then the readout.

        MuJoCo's step is a forward half (``mj_step1``: kinematics, collisions, velocities) and an
        integrating half (``mj_step2``). The forward half of a control step's first substep ran
        at the end of the previous step (or in :meth:`_forward`), at the state the step starts
        from: so the step begins with ``mj_step2`` and ends with ``mj_step1`` at the new state,
        which is also what the readout needs. The physics work is that of ``mj_step`` x
        ``decimation``. The sensors are on from the last substep's integrating half: its
        acceleration stage evaluates the readout's contact sensors (the contacts of the last
        substep, before its integration) and the G1's accelerometer; the last forward half the
        rest of the readout."""
        m, d, opt, n = self.model, self.data, self._opt, self.cfg.decimation
        if n > 1:
            mujoco.mj_step2(m, d)
            if n > 2:
                mujoco.mj_step(m, d, n - 2)
            mujoco.mj_step1(m, d)
        opt.disableflags = self._flags_readout
        mujoco.mj_step2(m, d)
        mujoco.mj_step1(m, d)
        opt.disableflags = self._flags_substep

    def _forward(self) -> None:
        """``mj_forward`` at the current state, readout sensors included (also the first forward
        half of the next step, see :meth:`_advance`)."""
        self._bind_model()
        self._opt.disableflags = self._flags_readout
        mujoco.mj_forward(self.model, self.data)  # contact sensors: the contacts of this state
        self._opt.disableflags = self._flags_substep

    @property
    def body_mat_w(self) -> np.ndarray:
        """Rotation matrices of the tracked bodies ``(B, 3, 3)`` (a copy, made on each access)."""
        return self.data.xmat.take(self.body_ids, 0).reshape(-1, 3, 3)

    def count_undesired_contacts(self) -> int:
        """Robot bodies other than the allowed ones (feet, hands) in at least one contact of
        ``data.contact`` as it is now (after a step: the contacts of the next step's first
        substep; the step's own count, of its last substep, is ``undesired_contact_count``)."""
        d = self.data
        if d.ncon == 0:
            return 0
        g = d.contact.geom  # (ncon, 2) geom ids
        hit = self._undesired_geom.take(g)
        if not np.logical_or.reduce(hit, axis=None):  # the common case: only feet and hands touch
            return 0
        return len(set(self._geom_bodyid.take(g[hit]).tolist()))

    def terrain_penetration(self) -> float:
        """Deepest penetration (m, >= 0) of a robot geom into a non-robot geom (terrain, floor)."""
        n = self.data.ncon
        if n == 0:
            return 0.0
        con = self.data.contact
        g = con.geom[:n]
        robot = self._geom_is_robot[g]
        mixed = robot[:, 0] != robot[:, 1]
        if not np.any(mixed):
            return 0.0
        return float(max(0.0, -np.min(con.dist[:n][mixed])))
