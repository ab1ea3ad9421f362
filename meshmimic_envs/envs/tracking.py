"""``MeshMimicEnv``: a Unitree G1 on a scene's terrain tracking the scene's reference clip."""

from __future__ import annotations

import functools
import math
import operator
import os
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from meshmimic_envs.clips.resample import resample_clip
from meshmimic_envs.envs import kernel
from meshmimic_envs.envs.config import TrackingCfg, resolve_cfg
from meshmimic_envs.envs.randomization import Randomizer
from meshmimic_envs.envs.readout import Readout, ReadoutSpec, add_readout_sensors
from meshmimic_envs.envs.reference import build_reference
from meshmimic_envs.envs.sampling import StartFrameSampler, perturb_start_state
from meshmimic_envs.envs.simulation import ModelSlot
from meshmimic_envs.envs.terms import fused
from meshmimic_envs.errors import InvalidAction, InvalidClip, InvalidConfig
from meshmimic_envs.robots import g1

ROBOT_PREFIX = "robot/"
SCAN_YAW_BINS = 256
"""Torso yaw bins of the precomputed height-scan cells."""
_ORI_6D = np.array([0, 3, 1, 4, 2, 5])
"""Per body, the readout's columns ``(x0, x1, x2, y0, y1, y2)`` of ``R_a^T R_b`` in the 6D order
(first two columns, row-major: ``x0, y0, x1, y1, x2, y2``)."""


_as_quantities = tuple.__new__  # a NamedTuple of a plain tuple, without its checks


def _bind(func, params: dict):
    """``func(env, **params)`` as a one-argument callable; ``func`` itself when ``params`` is empty
    (a plain call skips building the keyword dict every step)."""
    return functools.partial(func, **params) if params else func


def _raveled(term, env) -> np.ndarray:
    """``term(env)`` flattened to 1-D (for observation terms that return scalars or 2-D arrays)."""
    return np.ravel(term(env))


class MeshMimicEnv(gym.Env):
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
        from meshmimic_envs.terrain import sample_heights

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
            self._build_height_raster(sample_heights)
            n = cfg.height_scan_size
            g = (np.arange(n) - (n - 1) / 2) * cfg.height_scan_spacing
            gx, gy = np.meshgrid(g, g, indexing="xy")
            self._scan_offsets = np.stack([gx.ravel(), gy.ravel()], axis=1)  # (n*n, 2) yaw frame
            self._precompute_scan_cells()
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
        self._error_keys = ["error_" + k for k in self.errors]
        self._reward_plan = [
            ("reward_" + k, t.weight, _bind(t.func, t.params)) for k, t in cfg.rewards.items()
        ]
        self._termination_plan = [
            ("termination_" + k, t.time_out, _bind(t.func, t.params))
            for k, t in cfg.terminations.items()
        ]
        # the default terms' fast path (terms/fused.py), None for other configs
        self._reward_constants = fused.reward_constants(cfg.rewards)
        self._termination_constants = fused.termination_constants(cfg.terminations)
        self._info_keys = (
            "frame",
            *(key for key, _, _ in self._reward_plan),
            *self._error_keys,
            *(key for key, _, _ in self._termination_plan),
        )
        lim = np.float32(cfg.action_limit)
        self._action_limit = float(lim)
        self.action_space = spaces.Box(-lim, lim, (len(g1.JOINT_NAMES),), np.float32)
        self._renderer = None

    _SHARED = (
        "scene",
        "dt",
        "ref",
        "_readout_spec",
        "_flags_readout",
        "_flags_substep",
        "_raster",
        "_raster_flat",
        "_raster_stride",
        "_raster_res",
        "_raster_corner",
        "_raster_max",
        "_scan_offsets",
        "_raster_shape",
        "_scan_cells",
        "_scan_margin",
        "_scan_grid",
    )
    """What a :meth:`_sibling` takes from its template as it is (read-only after ``__init__``)."""

    # ---------------------------------------------------------------- model
    def _load_scene_parts(self) -> mujoco.MjModel:
        """The scene, its reference tables and the compiled model (robot, terrain, readout
        sensors) of ``self.cfg``."""
        from meshmimic_envs.scenes import load_scene
        from meshmimic_envs.terrain import compose_scene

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

    def _bind_model(self) -> None:
        """Make the shared model hold this robot's randomised fields before MuJoCo runs it
        (``envs/simulation.py``; nothing to write when this robot ran there last)."""
        if self._slot.owner is not self:
            self._slot.bind(self)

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

    def _build_height_raster(self, sample_heights) -> None:
        """Sample the terrain height once (``sample_heights``) on a ``height_raster_resolution``
        grid over the solids and the torso path of the clip, plus ``height_raster_margin``."""
        cfg = self.cfg
        xy = self.ref.body_pos_w[:, self.anchor, :2]
        bounds = np.asarray(self.scene.terrain.bounds(), dtype=float)  # (2, 3)
        lo = np.minimum(xy.min(axis=0), bounds[0, :2]) - cfg.height_raster_margin
        hi = np.maximum(xy.max(axis=0), bounds[1, :2]) + cfg.height_raster_margin
        res = cfg.height_raster_resolution
        xs, ys = np.arange(lo[0], hi[0] + res, res), np.arange(lo[1], hi[1] + res, res)
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
        heights = np.asarray(sample_heights(self.scene.terrain, pts), dtype=np.float64)
        self._raster = np.ascontiguousarray(heights.reshape(gx.shape))  # (ny, nx) m
        self._raster_flat, self._raster_stride = self._raster.ravel(), self._raster.shape[1]
        self._raster_res = res
        # cell (i, j) covers corner + [i, i + 1) * res: the nearest sample is a floor division
        self._raster_corner = np.array([xs[0], ys[0]]) - 0.5 * res
        self._raster_max = np.array([len(xs) - 1, len(ys) - 1], dtype=np.float64)

    def _precompute_scan_cells(self) -> None:
        """Flat raster offsets (yaw bin, point) of the scan grid relative to the torso's cell."""
        res = self._raster_res
        self._raster_shape = (self._raster.shape[1], self._raster.shape[0])  # (nx, ny)
        yaws = np.arange(SCAN_YAW_BINS) * (2 * np.pi / SCAN_YAW_BINS)
        c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
        ox, oy = self._scan_offsets[:, 0], self._scan_offsets[:, 1]
        di = np.rint((c * ox - s * oy) / res).astype(np.intp)  # (bins, N)
        dj = np.rint((s * ox + c * oy) / res).astype(np.intp)
        self._scan_cells = np.ascontiguousarray(dj * self._raster_shape[0] + di, dtype=np.int64)
        self._scan_margin = int(max(np.abs(di).max(), np.abs(dj).max())) + 1
        (x0, y0), (nx, ny) = self._raster_corner.tolist(), self._raster_shape
        self._scan_grid = (x0, y0, float(res), self._scan_margin, int(nx), int(ny))
        if 2 * self._scan_margin + 1 > min(self._raster_shape):
            raise InvalidConfig("height_raster_margin is too small for the height scan grid")

    def _build_observation_layout(self) -> None:
        """Slices of every term. Each distinct term is evaluated once per step; a group is then a
        single ``np.concatenate`` of its terms' values (cast to float32), so groups share their
        common terms."""
        self.observation_structure: dict[str, dict[str, slice]] = {}
        self._obs_noise, self._obs_gather = {}, {}
        self._obs_terms: list[tuple] = []  # distinct (term(env), size)
        keys: dict[tuple, int] = {}
        spaces_ = {}
        for group, terms in self.cfg.observations.items():
            layout, members, start, noise = {}, [], 0, []
            for name, term in terms.items():
                key = (name, term.func, repr(sorted(term.params.items())))
                if key not in keys:
                    call = _bind(term.func, term.params)
                    value = np.asarray(call(self))
                    if value.ndim != 1:  # scalars and (n, m) arrays: flattened every step
                        call = functools.partial(_raveled, call)
                    keys[key] = len(self._obs_terms)
                    self._obs_terms.append((call, value.size))
                k = keys[key]
                n = self._obs_terms[k][1]
                layout[name] = slice(start, start + n)
                members.append(k)
                noise.append(np.full(n, term.noise if group == "policy" else 0.0))
                start += n
            self.observation_structure[group] = layout
            self._obs_gather[group] = members
            scale = np.concatenate(noise).astype(np.float32) if noise else np.zeros(0, np.float32)
            if self.cfg.policy_noise and np.any(scale):
                lo, hi = np.flatnonzero(scale)[[0, -1]]
                self._obs_noise[group] = (
                    slice(lo, hi + 1),
                    2.0 * scale[lo : hi + 1],
                    scale[lo : hi + 1],
                )
            else:
                self._obs_noise[group] = None
            spaces_[group] = spaces.Box(-np.inf, np.inf, (start,), np.float32)
        self.observation_space = spaces.Dict(spaces_)
        self._plan_observation_groups()

    def _plan_observation_groups(self) -> None:
        """A group whose terms all appear in a larger group (the policy's in the critic's) is one
        ``take`` from that group's array instead of a concatenate of its own (a slice copy when
        its terms are a contiguous run of that group, as the default policy is of the critic).

        Noise: each noisy group has a float32 vector of its size holding ``-0.0`` outside its
        noisy span and the step's draw inside; the group is its gathered values plus that vector
        (adding ``-0.0`` leaves every float, zeros' signs included, as it is)."""
        gather, sizes = self._obs_gather, [n for _, n in self._obs_terms]
        self._obs_concat, self._obs_take = [], []
        self._obs_noise_draws, pads = [], {}
        for group, noise in self._obs_noise.items():
            if noise is None:
                continue
            span, twice, half = noise
            pad = np.full(self.observation_space[group].shape[0], -0.0, np.float32)
            self._obs_noise_draws.append((twice, half, pad[span]))  # draw: a view of the pad
            pads[group] = pad
        for group, members in gather.items():
            supersets = [
                g
                for g, other in gather.items()
                if len(other) > len(members) >= 1
                and set(members) <= set(other)
                and len(set(other)) == len(other)
            ]
            if not supersets:  # None: all the terms, in order (the list of values as it is)
                every = members == list(range(len(sizes)))
                self._obs_concat.append((group, None if every else members, pads.get(group)))
                continue
            source = max(supersets, key=lambda g: len(gather[g]))
            starts = np.cumsum([0] + [sizes[k] for k in gather[source]])
            at = {k: starts[i] for i, k in enumerate(gather[source])}
            index = np.concatenate([np.arange(at[k], at[k] + sizes[k]) for k in members])
            if np.array_equal(index, np.arange(index[0], index[0] + len(index))):
                index = slice(int(index[0]), int(index[0]) + len(index))  # a contiguous run
            self._obs_take.append((group, source, index, pads.get(group)))
        # terms that return an env attribute as it is are read with one attrgetter (a called
        # term's slot holds a placeholder attribute, then its value)
        calls = [term for term, _ in self._obs_terms]
        self._obs_called = [(i, c) for i, c in enumerate(calls) if not hasattr(c, "reads")]
        names = [getattr(c, "reads", "action") for c in calls]
        self._obs_read = operator.attrgetter(*names) if len(names) > 1 else None
        self._obs_calls = calls
        self._plan_kernel_observation()

    def _plan_kernel_observation(self) -> None:
        """When the one concatenated group (the critic's; the policy is taken from it) holds only
        terms the step kernel can copy (the default terms, without params), the kernel writes it
        (``kernel.OBS_SOURCES``) and :meth:`_observe` copies that buffer instead of gathering and
        concatenating the terms: the same float64 values cast to float32 in the same places."""
        from meshmimic_envs.envs.terms import observations as o

        at, nj = self._readout_offsets, self.num_joints
        sources = {  # term function -> (source, offset); sizes from the terms' values
            o.ref_joint_pos: (0, 0),
            o.ref_joint_vel: (1, 0),
            o.ref_anchor_pos_b: (2, 0),
            o.ref_anchor_ori_b: (2, 3),
            o.base_lin_vel_b: (2, 9),
            o.base_ang_vel_b: (3, 3),
            o.joint_pos_rel: (5, at["joint_pos"]),
            o.joint_vel: (4, at["joint_vel"]),
            o.last_action: (6, 0),
            o.body_pos_b: (4, at["body_pos_b"]),
            o.body_ori_b: (7, 0),
            o.height_scan: (8, 0),
            o.anchor_pos_w: (4, at["anchor_pos_w"]),
        }
        self._obs_kernel_group = None
        if len(self._obs_concat) != 1 or self._obs_concat[0][2] is not None:
            return  # several concatenated groups, or a noisy one: the term path
        group, members, _ = self._obs_concat[0]
        plan = []
        for k in range(len(self._obs_terms)) if members is None else members:
            call, size = self._obs_terms[k]
            if call not in sources or (call is o.joint_pos_rel and size != nj):
                return  # a term with params (a partial) or another function
            plan.append((*sources[call], size))
        self._obs_plan = np.array(plan, dtype=np.int64).reshape(-1, 3)
        self._obs_buffer = np.zeros(int(self._obs_plan[:, 2].sum()), np.float32)
        self._obs_kernel_group = group
        self._read_step()  # fill the buffer for an observation before the first reset

    # ---------------------------------------------------------------- per-step quantities
    def _build_step_tables(self) -> None:
        """Views of the readout and of the ``MjData`` arrays the step reads (MuJoCo never moves
        them), work buffers, and the reference's per-frame Python floats."""
        d, ref, a, nb = self.data, self.ref, self.anchor, len(self.body_ids)
        r = self.readout = Readout(self.model, d, self._readout_spec)
        v, at = r.views, r.offsets
        # world poses and velocities of the tracked bodies: views, always the last readout
        self.body_pos_w = v["body_pos_w"]  # (B, 3)
        self._body_quat_w2 = v["body_quat_w2"].reshape(-1)  # (B*8,) each quaternion twice
        self.body_quat_w = v["body_quat_w2"][:, 0]  # (B, 4)
        self.body_lin_vel_w, self.body_ang_vel_w = v["body_lin_vel_w"], v["body_ang_vel_w"]
        self.body_pos_b = v["body_pos_b"]  # (B, 3) R_a^T (p_b - p_a)
        self.body_pos_b_flat = self.body_pos_b.reshape(-1)  # (B*3,) view
        self.anchor_pos_w = v["anchor_pos_w"]  # (3,)
        self.anchor_mat_w = d.xmat[self.body_ids[a]].reshape(3, 3)  # (3, 3) view
        self.joint_pos = d.qpos[self.joint_qpos]  # (29,) views: always the current state
        self.joint_vel = d.qvel[self.joint_qvel]
        root_v = d.qvel[self.root_qvel]
        self.root_ang_vel_b = root_v[3:]
        self._ctrl = d.ctrl if self.ctrl_index == slice(0, self.model.nu) else None
        self._root_vel = root_v
        self._block = r.block
        self._ee_z_at = slice(at["ee_pos_w"] + 2, at["ee_pos_w"] + 3 * len(self.ee_list), 3)
        # the compiled step (envs/kernel.py) reads the readout block and one row per frame of the
        # reference table (kernel.ROW_BLOCKS)
        nj, ne = len(g1.JOINT_NAMES), len(self.ee_list)
        p0 = r.difference_offsets["body_pos_w"]
        m = ref.anchor_mat
        mid = np.broadcast_to(self.soft_joint_mid, (ref.num_frames, nj))
        blocks = {
            "ref_anchor": np.concatenate(
                [ref.body_pos_w[:, a], ref.body_quat_w[:, a], m[:, 0], m[:, :, 0], m[:, :, 1]],
                axis=1,
            ),
            "body_offset": ref.body_offset_w.reshape(ref.num_frames, -1),
            "quat_basis": ref.body_quat_yaw_basis,
            "ref_ee_z": ref.body_pos_w[:, self.ee_list, 2],
            "ref_termination": np.stack([ref.body_pos_w[:, a, 2], m[:, 2, 2]], axis=1),
            "diff_ref": np.concatenate([mid, ref.error_ref], axis=1),
        }
        row_at, at_ = {}, 0
        for name in kernel.ROW_BLOCKS:
            row_at[name] = at_
            at_ += blocks[name].shape[1]
        table = np.ascontiguousarray(
            np.concatenate([blocks[b] for b in kernel.ROW_BLOCKS], axis=1), dtype=np.float64
        )
        # the body-position part of each frame's row (zeros in ref.error_ref): the kernel writes
        # the re-anchored reference positions p^rel_b there
        p0 += row_at["diff_ref"]
        rel_pos_rows = table[:, p0 : p0 + 3 * nb].reshape(-1, nb, 3)  # (T, B, 3) views
        self._ref_ee_z = blocks["ref_ee_z"]
        x0, y0 = self._raster_corner.tolist()
        nx, ny = self._raster_shape
        layout = {
            "bodies": nb,
            "joints": nj,
            "end_effectors": ne,
            "contact_bodies": v["contact_found"].size,
            "root_axes_at": at["root_axes_w"],
            "ee_pos_at": at["ee_pos_w"],
            "differences_at": at["joint_pos_limit"],
            "contact_at": at["contact_found"],
            "body_quat_at": at["body_quat_w2"],
            "row_body_offset_at": row_at["body_offset"],
            "row_quat_basis_at": row_at["quat_basis"],
            "row_ee_z_at": row_at["ref_ee_z"],
            "row_termination_at": row_at["ref_termination"],
            "row_diff_at": row_at["diff_ref"],
            "scan_margin": self._scan_margin,
            "raster_nx": nx,
            "raster_ny": ny,
            "yaw_bins": SCAN_YAW_BINS,
        }
        self.kernel_layout = kernel.Layout(**{k: int(v) for k, v in layout.items()})
        self._kernel_layout = np.array(self.kernel_layout, dtype=np.int64)
        self._kernel_grid = np.array([x0, y0, self._raster_res])
        self._ori_index = (
            (at["body_axes_b"] + 6 * np.arange(nb)[:, None] + _ORI_6D).ravel().astype(np.int64)
        )
        # ref_anchor_pos_b (3), ref_anchor_ori_b (6), base_lin_vel_b (3): one buffer
        self._torso_frame = np.zeros(12)
        self.ref_anchor_pos_b = self._torso_frame[0:3]
        self.ref_anchor_ori_b = self._torso_frame[3:9]
        self.root_lin_vel_b = self._torso_frame[9:12]
        self.body_ori_b = np.zeros(6 * nb)  # 6d(R_a^T R_b), filled each step
        self.height_scan_values = np.zeros(len(self._scan_offsets))  # z_a - h, each step
        # the observation group the kernel writes (_plan_observation_groups; none until then)
        self._obs_plan = np.zeros((0, 3), np.int64)
        self._obs_buffer = np.zeros(0, np.float32)
        self._readout_offsets = at
        # per frame, the rows the step reads (a list index instead of four NumPy indexings)
        self._frame_rows = list(
            zip(
                ref.joint_pos_horizon,
                ref.joint_vel_horizon,
                table,
                rel_pos_rows,
                strict=True,
            )
        )

    @property
    def ref_body_pos_w(self) -> np.ndarray:
        """Reference positions of the tracked bodies at ``frame`` ``(B, 3)`` m (a view)."""
        return self.ref.body_pos_w[self.frame]

    @property
    def ref_body_quat_w(self) -> np.ndarray:
        """Reference orientations at ``frame`` ``(B, 4)`` wxyz (a view)."""
        return self.ref.body_quat_w[self.frame]

    @property
    def ref_body_lin_vel_w(self) -> np.ndarray:
        """Reference linear velocities at ``frame`` ``(B, 3)`` m/s (a view)."""
        return self.ref.body_lin_vel_w[self.frame]

    @property
    def ref_body_ang_vel_w(self) -> np.ndarray:
        """Reference angular velocities at ``frame`` ``(B, 3)`` rad/s (a view)."""
        return self.ref.body_ang_vel_w[self.frame]

    @property
    def body_mat_w(self) -> np.ndarray:
        """Rotation matrices of the tracked bodies ``(B, 3, 3)`` (a copy, made on each access)."""
        return self.data.xmat.take(self.body_ids, 0).reshape(-1, 3, 3)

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

    def _read_step(self) -> None:
        """The quantities the terms share, from the readout and the reference at ``frame``: one
        call of the compiled :func:`~meshmimic_envs.envs.kernel.read_step` (re-anchoring, the
        torso-frame terms, the tracking errors, the termination heights and the height scan; see
        its module for the formulas)."""
        f = self.frame
        rows = self._frame_rows[f]
        self.ref_joint_pos_window, self.ref_joint_vel_window, row, self.ref_rel_body_pos_w = rows
        q = self.step_quantities = _as_quantities(
            kernel.StepQuantities,
            kernel.read_step_raw(
                self._block,
                self._root_vel,
                row,
                self._kernel_layout,
                self.soft_joint_half,
                self.action,
                self.prev_action,
                self._ori_index,
                self._raster_flat,
                self._scan_cells,
                self._kernel_grid,
                self._torso_frame,
                self.body_ori_b,
                self.height_scan_values,
                self.ref_joint_pos_window,
                self.ref_joint_vel_window,
                self.default_joint_pos,
                self._obs_plan,
                self._obs_buffer,
            ),
        )
        self.action_rate_sq, self.joint_limit_excess = q.action_rate, q.joint_limit_excess
        self.undesired_contact_count = int(q.undesired_contacts)
        self._ee_z_error, self._anchor_z_error = q.ee_z_error, q.anchor_z_error
        self._gravity_z_error = q.gravity_z_error
        self.errors = {
            "anchor_pos": q.anchor_pos,
            "anchor_ori": q.anchor_ori,
            "body_pos": q.body_pos,
            "body_ori": q.body_ori,
            "body_lin_vel": q.body_lin_vel,
            "body_ang_vel": q.body_ang_vel,
            "joint_pos": q.joint_pos,
            "joint_vel": q.joint_vel,
        }

    @property
    def anchor_z(self) -> float:
        """Torso height of the last readout, m (a Python float)."""
        return self._block.item(2)

    @property
    def ee_pos_z(self) -> list[float]:
        """End-effector heights of the last readout, m (Python floats)."""
        return self.readout.scalars[self._ee_z_at].tolist()

    @property
    def ref_ee_pos_z(self) -> list[float]:
        """Reference end-effector heights at ``frame``, m (Python floats)."""
        return self._ref_ee_z[self.frame].tolist()

    def terrain_heights(self, points_xy: np.ndarray) -> np.ndarray:
        """Terrain surface height (m) at ``points_xy (N, 2)``: nearest cell of the height raster."""
        idx = (points_xy - self._raster_corner) * (1.0 / self._raster_res)
        np.clip(idx, 0.0, self._raster_max, out=idx)
        idx = idx.astype(np.intp)
        return self._raster_flat[idx[:, 1] * self._raster_stride + idx[:, 0]]

    def scan_points_xy(self) -> np.ndarray:
        """The critic's height-scan points (N, 2), world xy: the grid turned by the torso's yaw."""
        c, s = self.anchor_mat_w[:2, 0].tolist()
        norm = math.hypot(c, s) or 1.0
        rot = np.array([[c / norm, s / norm], [-s / norm, c / norm]])  # row vectors: p @ rot = Rz p
        return self._scan_offsets @ rot + self.anchor_pos_w[:2]

    def scan_heights(self) -> np.ndarray:
        """Terrain heights (m) near :meth:`scan_points_xy`, fast: the grid's raster cells are
        precomputed for :data:`SCAN_YAW_BINS` torso yaws; a point lands within one cell plus
        ``0.7 m * pi / bins`` of its exact place (under 3 cm per axis). The result is read-only and
        reused while the torso stays in the same raster cell and yaw bin."""
        # torso x, y and R_a[0, 0], R_a[1, 0] of the last readout
        x, y, c, sn = self._block[[0, 1, 7, 8]].tolist()
        k = int(round(math.atan2(sn, c) * (SCAN_YAW_BINS / (2 * math.pi)))) % SCAN_YAW_BINS
        # Python floats and ints throughout: NumPy scalars cost several times more
        x0, y0, res, m, nx, ny = self._scan_grid
        i = min(max(int((x - x0) / res), m), nx - 1 - m)
        j = min(max(int((y - y0) / res), m), ny - 1 - m)
        key = (k, j * nx + i)
        if key != self._scan_key:  # the torso moved to another cell or yaw bin: gather anew
            self._scan_key = key
            self._scan_last = self._raster_flat.take(self._scan_cells[k] + key[1])
            self._scan_last.flags.writeable = False  # shared by later calls with the same key
        return self._scan_last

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

    # ---------------------------------------------------------------- gym API
    def _reset_physics(self, frame: int, *, noise: bool) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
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

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        offsets = self.randomizer.reset(self.np_random, 0.0)  # written into the model
        self._slot.owner = self
        self.default_joint_pos = self.nominal_joint_pos + offsets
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
        return self._step(self.check_action(action))

    def _step(self, action: np.ndarray):
        """:meth:`step` of a checked action (a float64 ``(29,)`` array the env may keep)."""
        self._step_physics(action)
        return self._evaluate()

    def _step_physics(self, action: np.ndarray) -> None:
        """The simulation half of :meth:`_step`: the control, a push, the physics, the next frame
        and the step kernel (MuJoCo and the kernel release the GIL: the batch runs this half of
        its robots on its threads, then their managers, :meth:`_evaluate`, together)."""
        if self._slot.owner is not self:  # another robot ran on the shared model last
            self._slot.bind(self)
        self.prev_action, self.action = self.action, action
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
        self._read_step()

    def _evaluate(self):
        rc, tc = self._reward_constants, self._termination_constants
        if rc is None or tc is None:
            return self._evaluate_terms()
        # the default terms in one call each (terms/fused.py; equal to _evaluate_terms)
        values = fused.default_rewards(self, rc)
        reward = 0.0
        for value in values:  # in config order, as _evaluate_terms adds them
            reward += value
        hits = fused.default_terminations(self, tc)
        terminated = hits[0] or hits[1] or hits[2]
        truncated = hits[3] and not terminated
        if terminated or truncated:
            self.sampler.record(self.frame, failed=terminated)
        info = dict(
            zip(self._info_keys, [self.frame, *values, *self.errors.values(), *hits], strict=True)
        )
        return self._observe(), reward, terminated, truncated, info

    def _evaluate_terms(self):
        """:meth:`_evaluate` for any config: each term called in turn."""
        info: dict[str, Any] = {"frame": self.frame}
        reward = 0.0
        for key, weight, term in self._reward_plan:
            value = weight * term(self)
            info[key] = value
            reward += value
        info.update(zip(self._error_keys, self.errors.values(), strict=True))
        terminated = truncated = False
        for key, time_out, term in self._termination_plan:
            hit = bool(term(self))
            info[key] = hit
            if time_out:
                truncated |= hit
            else:
                terminated |= hit
        truncated = truncated and not terminated
        if terminated or truncated:
            self.sampler.record(self.frame, failed=terminated)
        return self._observe(), reward, terminated, truncated, info

    def reward_terms(self) -> dict[str, float]:
        """The unweighted reward terms at the current state (for analysis and tests)."""
        return {name: float(t.func(self, **t.params)) for name, t in self.cfg.rewards.items()}

    def termination_terms(self) -> dict[str, bool]:
        """Each termination term at the current state."""
        return {name: bool(t.func(self, **t.params)) for name, t in self.cfg.terminations.items()}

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

    def _observe(self) -> dict[str, np.ndarray]:
        if self._obs_kernel_group is not None:
            return self._observe_kernel()
        if self._obs_read is None:
            values = [term(self) for term in self._obs_calls]
        else:
            values = list(self._obs_read(self))
            for i, term in self._obs_called:
                values[i] = term(self)
        for twice, half, draw in self._obs_noise_draws:  # noisy groups in their configured order
            # U(-n, n) = 2 n U(0, 1) - n over the span of noisy terms (a view of the group's pad)
            self.np_random.random(len(draw), dtype=np.float32, out=draw)
            np.multiply(twice, draw, out=draw)
            draw -= half
        out = dict.fromkeys(self._obs_gather)  # the groups in their configured order
        for group, members, pad in self._obs_concat:
            # one concatenate per group, cast to float32 as it copies: a new array
            arr = (
                np.concatenate(
                    values if members is None else [values[k] for k in members],
                    dtype=np.float32,
                    casting="same_kind",
                )
                if members != []
                else np.zeros(0, np.float32)
            )
            if pad is not None:
                np.add(arr, pad, out=arr)
            out[group] = arr
        for group, source, index, pad in self._obs_take:  # a group of another group's terms
            src = out[source]
            if type(index) is slice:  # a contiguous run: a copy, or its sum with the noise
                out[group] = src[index].copy() if pad is None else np.add(src[index], pad)
            else:
                arr = out[group] = src.take(index)
                if pad is not None:
                    np.add(arr, pad, out=arr)
        return out

    def _observe_kernel(self) -> dict[str, np.ndarray]:
        """:meth:`_observe` when the step kernel wrote the concatenated group
        (:meth:`_plan_kernel_observation`): its buffer copied, the other groups taken from it
        with their noise, drawn as :meth:`_observe` draws it."""
        for twice, half, draw in self._obs_noise_draws:
            self.np_random.random(len(draw), dtype=np.float32, out=draw)
            np.multiply(twice, draw, out=draw)
            draw -= half
        out = dict.fromkeys(self._obs_gather)
        out[self._obs_kernel_group] = self._obs_buffer.copy()
        for group, source, index, pad in self._obs_take:
            src = out[source]
            if type(index) is slice:
                out[group] = src[index].copy() if pad is None else np.add(src[index], pad)
            else:
                arr = out[group] = src.take(index)
                if pad is not None:
                    np.add(arr, pad, out=arr)
        return out

    # ---------------------------------------------------------------- pickle, deepcopy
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
        self.action, self.prev_action = state["action"], state["prev_action"]
        self.default_joint_pos = state["default_joint_pos"]
        self.__dict__.update(state["extra"])
        self._read_step()

    # ---------------------------------------------------------------- rendering
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from meshmimic_envs.envs.render import render_rgb

        self._bind_model()
        return render_rgb(self)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
