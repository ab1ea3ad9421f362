"""``MeshMimicEnv``: a Unitree G1 on a scene's terrain tracking the scene's reference clip."""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from meshmimic_envs.envs.command import MotionCommand
from meshmimic_envs.envs.config import TrackingCfg, resolve_cfg
from meshmimic_envs.envs.heightscan import SCAN_YAW_BINS, HeightRaster, HeightScan
from meshmimic_envs.envs.managers import TermManagers
from meshmimic_envs.envs.observation_manager import ObservationManager
from meshmimic_envs.envs.randomization import Randomizer
from meshmimic_envs.envs.render import render_rgb
from meshmimic_envs.envs.robot_step import CompiledStep
from meshmimic_envs.envs.sampling import StartFrameSampler
from meshmimic_envs.envs.simulation import ROBOT_PREFIX, ModelSlot, Simulation
from meshmimic_envs.errors import InvalidAction, InvalidConfig
from meshmimic_envs.robots import g1

__all__ = ["ROBOT_PREFIX", "SCAN_YAW_BINS", "MeshMimicEnv"]

_FLOAT32, _FLOAT64 = np.dtype(np.float32), np.dtype(np.float64)


class MeshMimicEnv(
    Simulation, MotionCommand, HeightScan, ObservationManager, TermManagers, CompiledStep, gym.Env
):
    """Motion tracking on terrain: the G1 follows a scene's reference clip (BeyondMimic's tracking
    MDP).

    ## Description
    A Unitree G1 (29 DoF, mjlab model, BeyondMimic gains) stands on the terrain of a MeshMimic scene
    (``datasets/<Scene>/``: boxes and meshes built from a human capture) and must reproduce the
    scene's reference clip, a retargeted human motion that climbs, jumps or vaults on that terrain.
    Physics runs at 200 Hz (5 ms, implicitfast, Newton), control at 50 Hz (4 substeps); the clip is
    played at 50 Hz.

    ## Action Space
    ``Box(-action_limit, action_limit, (29,), float32)`` in
    :data:`~meshmimic_envs.robots.g1.JOINT_NAMES` order. Each joint's position servo gets the target
    ``q0 + ACTION_SCALE * a`` (rad), where ``q0`` is the default stance (plus the episode's joint
    offsets when randomising); the servos apply ``kp (target - q) - kd dq`` clamped to the motor's
    effort limit.

    ## Observation Space
    ``Dict(policy=Box, critic=Box)`` (float32). ``observation_structure`` gives each term's slice:

    - ``policy``: ``ref_joint_pos``, ``ref_joint_vel`` (reference joints at frames ``t-5..t+5``, 11
      x 29 each), ``ref_anchor_pos_b`` (3, reference torso position in the robot torso frame),
      ``ref_anchor_ori_b`` (6, its orientation as the 6D representation), ``base_lin_vel_b`` (3),
      ``base_ang_vel_b`` (3), ``joint_pos_rel`` (29), ``joint_vel`` (29), ``last_action`` (29). In
      training, BeyondMimic's uniform noise is added (0.25 m, 0.05, 0.5 m/s, 0.2 rad/s, 0.01 rad,
      0.5 rad/s). The ``-NoStateEst`` variant (``state_estimation=False``) has no
      ``ref_anchor_pos_b`` and no ``base_lin_vel_b``.
    - ``critic``: the same terms without noise (always with the two state-estimation terms), plus
      ``body_pos_b`` (14 x 3) and ``body_ori_b`` (14 x 6) of the tracked bodies in the torso frame,
      ``height_scan`` (11 x 11 torso heights above the terrain on a 0.1 m yaw-aligned grid) and
      ``anchor_pos_w`` (3, the global torso position).

    ## Rewards
    ``reward = sum_k weight_k * term_k`` (not multiplied by dt); ``info["reward_<k>"]`` holds each
    weighted term. Tracking terms are ``exp(-err / std^2)`` (see
    :mod:`meshmimic_envs.envs.terms.rewards`): ``anchor_pos_error_exp`` 0.5 / 0.3 m,
    ``anchor_ori_error_exp`` 0.5 / 0.4 rad, ``body_pos_error_exp`` 1.0 / 0.3 m,
    ``body_ori_error_exp`` 1.0 / 0.4 rad, ``body_lin_vel_error_exp`` 1.0 / 1.0 m/s,
    ``body_ang_vel_error_exp`` 1.0 / 3.14 rad/s; penalties ``action_rate_l2`` -0.1,
    ``joint_pos_limits`` -10 (beyond 90 % of each range), ``undesired_contacts`` -0.1 per body other
    than feet and hands in contact. ``info["error_<k>"]`` holds the raw tracking errors (squared,
    m^2, rad^2, ...).

    ## Starting State
    Reference-state initialisation: a start frame drawn by adaptive, failure-weighted bins of 1 s;
    the G1 is put in the reference pose and velocity of that frame plus uniform noise (pelvis +-5 cm
    xy, +-1 cm z, +-0.1 rad roll/pitch, +-0.2 rad yaw, velocities, joints +-0.1 rad). With
    ``play=True``: frame 0, no noise. ``reset(options={"frame": k})`` starts at frame ``k``.

    ## Episode End
    ``terminated`` when the torso height error exceeds 0.25 m (``bad_anchor_pos_z``), the gravity
    direction in the torso frame differs from the reference's by more than 0.8 in z
    (``bad_anchor_ori``), or a foot or hand height error exceeds 0.25 m (``bad_ee_pos_z``).
    ``truncated`` when the clip ends (``time_out``).

    ## Arguments
    ``MeshMimicEnv(*, scene=None, scene_dir=None, state_estimation=True, play=False,
    gentle=None, action_offset=None, cfg=None, render_mode=None, width=640, height=480)``, also
    the keyword arguments of ``gym.make``: ``scene`` a name under ``datasets_root()`` or
    ``scene_dir`` a scene folder; ``play`` turns noise and randomisation (friction, torso CoM,
    joint offsets, pushes) off; ``gentle=True`` the gentle training distribution;
    ``action_offset="reference"`` residual actions (PD target ``q^ref_t + scale * a``); ``cfg`` a
    full :class:`~meshmimic_envs.envs.config.TrackingCfg` or its ``to_dict()`` form (a run's or a
    bundle's recorded config) wins over ``scene``, ``scene_dir`` and ``state_estimation``, with
    ``play`` applied on top (:func:`~meshmimic_envs.envs.config.resolve_cfg`);
    ``render_mode="rgb_array"`` renders the robot, the terrain and a translucent reference ghost
    (``MUJOCO_GL=egl`` headless).

    ## Version History
    - v0: initial release (BeyondMimic tracking MDP, asymmetric observations, terrain height scan).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        *,
        scene: str | None = None,
        scene_dir: str | os.PathLike | None = None,
        state_estimation: bool = True,
        play: bool = False,
        gentle: bool | None = None,
        action_offset: str | None = None,
        cfg: TrackingCfg | dict | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
    ):
        cfg = resolve_cfg(  # the presets, or a copy of cfg (its to_dict() form too)
            cfg=cfg,
            scene=scene,
            scene_dir=scene_dir,
            state_estimation=state_estimation,
            play=play,
            gentle=gentle,
            action_offset=action_offset,
        )
        if cfg.scene is None and cfg.scene_dir is None:
            raise InvalidConfig(
                "MeshMimicEnv needs scene=<name> (under datasets_root()) or scene_dir=<folder>"
            )
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise InvalidConfig(
                f"render_mode {render_mode!r} is not supported; valid choices: None, "
                f"{', '.join(self.metadata['render_modes'])}"
            )
        self.cfg, self.render_mode, self.width, self.height = cfg, render_mode, width, height
        self._construct(None, None)

    @classmethod
    def _sibling(cls, template: MeshMimicEnv, slot: ModelSlot | None = None) -> MeshMimicEnv:
        """A robot like ``template`` (its config, render settings, scene, reference and height
        raster, shared read-only) stepping on ``slot``'s model (default: the template's), with
        its own ``MjData``, generator, sampler and randomised fields: what ``MeshMimicEnv(**the
        same kwargs)`` gives, without loading and compiling the scene again
        (``envs/simulation.py``)."""
        env = cls.__new__(cls)
        env.cfg, env.render_mode = template.cfg, template.render_mode
        env.width, env.height = template.width, template.height
        env._construct(template, slot or template._slot)
        return env

    def _construct(self, template: MeshMimicEnv | None, slot: ModelSlot | None) -> None:
        """The rest of ``__init__``: the scene, reference and compiled model (from ``template``
        when given, onto ``slot``), then this robot's own state."""
        cfg = self.cfg
        if template is None:
            self._slot = ModelSlot(self._load_scene_parts())
            # the substeps skip MuJoCo's sensor stage; _advance evaluates the sensors at the end
            opt = self._slot.model.opt
            self._flags_readout = int(opt.disableflags)
            self._flags_substep = self._flags_readout | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
            opt.disableflags = self._flags_substep
        else:
            for name in self._SHARED:
                setattr(self, name, getattr(template, name))
            self._slot = slot
        self.model = self._slot.model
        self.data = mujoco.MjData(self.model)
        self._opt = self.model.opt
        m = self.model
        self._index_model()
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}

        tracked = list(cfg.tracked_bodies)
        self.anchor = tracked.index(cfg.anchor_body)
        self._root_in_tracked = tracked.index(g1.ROOT_BODY) if g1.ROOT_BODY in tracked else None
        self.num_tracked_bodies, self.num_joints = len(tracked), len(g1.JOINT_NAMES)
        self.ee_index = np.array([tracked.index(b) for b in cfg.end_effectors])
        self.ee_list = self.ee_index.tolist()
        self.nominal_joint_pos = g1.DEFAULT_JOINT_POS.copy()
        self.default_joint_pos = self.nominal_joint_pos.copy()
        self.action_scale = g1.ACTION_SCALE.copy()
        if cfg.action_offset not in ("default", "reference"):
            raise InvalidConfig(
                f"TrackingCfg.action_offset must be 'default' or 'reference', got "
                f"{cfg.action_offset!r}"
            )
        # residual actions: (F, 29) offset (q^ref_t - q0_nominal) / scale of each frame
        self._action_offset = (
            (self.ref.joint_pos - self.nominal_joint_pos) / self.action_scale
            if cfg.action_offset == "reference"
            else None
        )
        limits = g1.joint_limits()
        mid, half = limits.mean(axis=1), 0.5 * (limits[:, 1] - limits[:, 0])
        self.joint_limits = limits
        self.soft_joint_mid, self.soft_joint_half = mid, cfg.soft_joint_limit_factor * half
        self.soft_joint_limits = np.stack(
            [mid - cfg.soft_joint_limit_factor * half, mid + cfg.soft_joint_limit_factor * half],
            axis=1,
        )

        if template is None:
            self.height_raster = HeightRaster(
                self.scene.terrain,
                self.ref.body_pos_w[:, self.anchor, :2],
                resolution=cfg.height_raster_resolution,
                margin=cfg.height_raster_margin,
                scan_size=cfg.height_scan_size,
                scan_spacing=cfg.height_scan_spacing,
            )
        self._scan_key, self._scan_last = None, None  # the last gather (yaw bin, cell)
        self._build_step_tables()

        self.sampler = StartFrameSampler(self.ref.num_frames, self.ref.fps, cfg.sampling)
        self.randomizer = Randomizer(
            m,
            cfg.randomization,
            robot_geoms=self._robot_collision_geoms,
            torso_body=self.body_ids[self.anchor],
            num_joints=len(g1.JOINT_NAMES),
        )
        if template is not None:  # the nominal fields, whatever the shared model holds now
            rz, nominal = self.randomizer, template.randomizer
            rz.nominal_friction, rz.nominal_torso_ipos = (
                nominal.nominal_friction,
                nominal.nominal_torso_ipos,
            )
            rz.friction[:], rz.torso_ipos[:] = rz.nominal_friction, rz.nominal_torso_ipos

        self.action = np.zeros(len(g1.JOINT_NAMES))
        self.prev_action = np.zeros(len(g1.JOINT_NAMES))
        self.frame = 0
        self._last_frame = self.ref.num_frames - 1
        self._reset_physics(0, noise=False)
        self._build_observation_layout()
        self._build_term_plans()
        self._build_fused_step()
        self._build_compiled_step()
        lim = np.float32(cfg.action_limit)
        self._action_limit = float(lim)
        self._action_shape = (len(g1.JOINT_NAMES),)
        self.action_space = spaces.Box(-lim, lim, (len(g1.JOINT_NAMES),), np.float32)
        self._renderer = None

    _SHARED = (
        "scene",
        "dt",
        "ref",
        "_readout_spec",
        "_flags_readout",
        "_flags_substep",
        "height_raster",
    )
    """What a :meth:`_sibling` takes from its template as it is (read-only after ``__init__``)."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        offsets = self.randomizer.reset(self.np_random, 0.0)  # written into the model
        self._slot.owner = self
        np.add(self.nominal_joint_pos, offsets, out=self.default_joint_pos)  # in place
        if "frame" in options:
            frame = int(options["frame"])
            if not 0 <= frame < self.ref.num_frames - 1:
                raise InvalidConfig(
                    f"reset frame {frame} is outside [0, {self.ref.num_frames - 2}]"
                )
        elif self.cfg.play:
            frame = 0
        else:
            frame = self.sampler.sample(self.np_random)
        self.start_frame = frame
        self.action[:] = 0.0
        self.prev_action[:] = 0.0
        self._reset_physics(frame, noise=not self.cfg.play and options.get("noise", True))
        return self._observe(), {"frame": self.frame, "start_frame": frame}

    def check_action(self, action) -> np.ndarray:
        """``action`` as a new float64 array of shape ``(29,)``, clipped to the action space.

        Raises:
            InvalidAction: the shape is not ``(29,)``, the dtype is not a real number type
                (bool, complex, object and strings are refused), or a value is NaN or infinite.
                Nothing in the env changes, so the next valid step or reset works as usual."""
        a = action if type(action) is np.ndarray else np.asarray(action)
        n = self.num_joints
        if a.shape != (n,):
            raise InvalidAction(
                f"action has shape {a.shape}, expected ({n},) (the G1's joints in "
                "meshmimic_envs.robots.g1.JOINT_NAMES order)"
            )
        if a.dtype.kind not in "fiu":
            raise InvalidAction(f"action has dtype {a.dtype}, expected a float or integer type")
        a = a.astype(np.float64)  # a copy the env keeps
        lim = self._action_limit
        if a.min() >= -lim and a.max() <= lim:  # the common case; False for NaN
            return a
        if not np.isfinite(a).all():
            raise InvalidAction(
                f"action has non-finite values at joints {np.flatnonzero(~np.isfinite(a)).tolist()}"
            )
        return np.clip(a, -lim, lim, out=a)

    def step(self, action):
        """One control step; ``action`` is checked and clipped by :meth:`check_action` (raises
        :class:`~meshmimic_envs.errors.InvalidAction`, leaving the env as it was)."""
        compiled = self._compiled
        if type(action) is np.ndarray and action.dtype == _FLOAT32:
            action = action.astype(np.float64)  # the compiled step's one signature (compile once)
        if (  # the common case: the compiled step checks the range itself, without a copy
            compiled is not None
            and type(action) is np.ndarray
            and action.dtype == _FLOAT64
            and action.shape == self._action_shape
            and action.flags.c_contiguous
            and self._fused_step is not None
            and self._compiled_ready(compiled[0][0])
        ):
            out = self._step_compiled(action, self._action_limit)
            if out is not None:
                return out
        return self._step(self.check_action(action))

    def _step(self, action: np.ndarray):
        """:meth:`step` of a checked action (a float64 ``(29,)`` array the env may keep)."""
        compiled = self._compiled
        if (
            compiled is not None
            and self._fused_step is not None
            and self._compiled_ready(compiled[0][0])
        ):
            return self._step_compiled(action)  # physics and MDP in one compiled call
        if self._fused_step is not None:  # the default MDP: one compiled call after the physics
            self._physics_half(action)
            return self._evaluate_fused()
        self._step_physics(action)
        return self._evaluate()

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current state (with noise when training)."""
        return self._observe()

    def set_state(
        self, qpos: np.ndarray, qvel: np.ndarray | None = None, *, frame: int | None = None
    ) -> None:
        """Put the robot in ``qpos (36,)`` (root xyz, quat wxyz, joints) and ``qvel (35,)`` (zero if
        None) against reference ``frame`` (default: the current one); no physics step
        (``mj_forward`` only). Write the state through this method: a step starts from MuJoCo's
        state as it is, and the terms read the readout of the last step or ``set_state``."""
        d = self.data
        d.qpos[self.qpos_slice] = qpos
        d.qvel[self.qvel_slice] = 0.0 if qvel is None else qvel
        if frame is not None:
            if not 0 <= int(frame) < self.ref.num_frames:
                raise InvalidConfig(f"frame {frame} is outside [0, {self.ref.num_frames - 1}]")
            self.frame = int(frame)
        self._forward()
        self._read_step()

    def set_reference_state(self, frame: int) -> None:
        """Put the robot exactly in the reference state of ``frame`` (kinematic replay; no physics
        step)."""
        self.set_state(self.ref.qpos[frame], self.ref.qvel[frame], frame=frame)

    def __getstate__(self) -> dict[str, Any]:
        """What rebuilds the env: its constructor arguments and its state (MuJoCo's ``MjData``
        whole, the randomised model fields, the generator, the episode's Python state). The
        env's arrays are views of ``MjData`` and of its tables, so a plain copy of ``__dict__``
        would read frozen arrays; :meth:`__setstate__` builds a fresh env and puts the state
        back, so the copy steps exactly like the original."""
        rz = self.randomizer
        return {
            "init": dict(
                cfg=self.cfg, render_mode=self.render_mode, width=self.width, height=self.height
            ),
            "data": self.data,
            "friction": rz.friction.copy(),
            "torso_ipos": rz.torso_ipos.copy(),
            "next_push_time": rz.next_push_time,
            "failure_rate": self.sampler.failure_rate.copy(),
            "rng": None if self._np_random is None else self._np_random.bit_generator.state,
            "rng_seed": self._np_random_seed,
            "frame": self.frame,
            "start_frame": getattr(self, "start_frame", None),
            "action": self.action.copy(),
            "prev_action": self.prev_action.copy(),
            "default_joint_pos": self.default_joint_pos.copy(),
            "extra": {k: v for k, v in self.__dict__.items() if k in self._PICKLED_EXTRA},
        }

    _PICKLED_EXTRA: tuple[str, ...] = ("spec",)
    """Attributes outside the state that a copy keeps as they are (Gymnasium's ``spec``)."""

    def __setstate__(self, state: dict[str, Any]) -> None:
        MeshMimicEnv.__init__(self, **state["init"])
        self._restore(state)

    def _restore(self, state: dict[str, Any]) -> None:
        """Put the state of :meth:`__getstate__` into this env (built from ``state["init"]``)."""
        m, rz = self.model, self.randomizer
        rz.friction[:] = state["friction"]
        rz.torso_ipos[:] = state["torso_ipos"]
        self._slot.bind(self)
        rz.next_push_time = state["next_push_time"]
        self.sampler.failure_rate[:] = state["failure_rate"]
        if state["rng"] is not None:
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = state["rng"]
            self._np_random, self._np_random_seed = rng, state["rng_seed"]
        mujoco.mj_copyData(self.data, m, state["data"])  # into the arrays the views read
        self.frame = state["frame"]
        if state["start_frame"] is not None:
            self.start_frame = state["start_frame"]
        self.action[:], self.prev_action[:] = state["action"], state["prev_action"]
        self.default_joint_pos[:] = state["default_joint_pos"]
        self.__dict__.update(state["extra"])
        self._read_step()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        self._bind_model()
        return render_rgb(self)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
