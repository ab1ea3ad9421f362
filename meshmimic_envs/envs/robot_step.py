"""The compiled robot step: a control step of the default MDP, physics and all, in one numba call
for one robot (the single env) or for a worker's chunk of robots (the batched env).

What a step of the default config runs in Python otherwise, robot by robot (``MeshMimicEnv.
_physics_half`` then ``_mdp_step``): write the robot's randomised fields into the shared model
when another robot ran there last, ``prev_action <- action <- a`` (plus the frame's reference
offset for residual actions), ``ctrl = scale * a + q0``, the substeps (``mj_step2``, ``mj_step``
x (n - 2), ``mj_step1``, the sensor flag on, ``mj_step2``, ``mj_step1``, the flag off: see
``Simulation._advance``), the next frame, then ``terms/fused.step_mdp`` (the step kernel, the
rewards, the terminations, both observation groups with the policy noise). :func:`step_robots`
runs exactly these operations in this order, with the C functions of the same ``libmujoco``
(``envs/mjcall.py``) and the same compiled MDP, so the floats are bit for bit those of the
Python path (``tests/test_env_regression.py``, ``tests/test_vector.py``,
``tests/test_robot_step.py``); it holds no GIL, so a batch's workers run their chunks fully in
parallel and the per-robot Python (about 20-40 us a robot-step) is gone.

A robot reaches its arrays through a row of addresses (:data:`POINTERS`, built by
:func:`robot_pointers`), so the arrays must never be replaced, only written into: the env keeps
``action``, ``prev_action``, ``default_joint_pos``, the randomizer's fields and the kernel's
buffers in place (``envs/tracking.py``, ``envs/simulation.py``). Robots whose step needs Python
(a push is due: the push draws from the robot's NumPy generator) take the Python path for that
step; the env decides that before the call.
"""

from __future__ import annotations

import os

import numba
import numpy as np

from meshmimic_envs.envs import mjcall
from meshmimic_envs.envs.mjcall import call_model_data, f32_array, f64_array, store_int32
from meshmimic_envs.envs.terms import fused
from meshmimic_envs.envs.terms.fused import step_mdp

POINTERS = (
    "model",  # mjModel* (the robot's worker's model)
    "data",  # mjData*
    "disableflags",  # &model->opt.disableflags
    "geom_friction",  # model.geom_friction (ngeom, 3)
    "body_ipos",  # model.body_ipos (nbody, 3)
    "friction",  # the robot's randomised friction (G,)
    "torso_ipos",  # the robot's torso CoM (3,)
    "action",  # (29,) float64
    "prev_action",  # (29,)
    "default_joint_pos",  # (29,) q0
    "ctrl",  # data.ctrl (nu,)
    "block",  # the readout block of data.sensordata
    "root_vel",  # data.qvel[root dofs] (6,)
    "table",  # the robot's per-frame reference table (frames, row)
    "torso_frame",  # the kernel's torso-frame buffer (12,)
    "body_ori",  # the kernel's 6D buffer (B*6,)
    "scan",  # the height-scan buffer
    "obs_buffer",  # the kernel's critic group (float32)
    "pad",  # the policy pad (float32)
    "rng_next",  # the generator's next_uint32 (0 without noise)
    "rng_state",  # its state
)
"""The columns of a robot's address row, in order."""
(
    _MODEL,
    _DATA,
    _FLAGS,
    _FRICTION_COL,
    _IPOS,
    _FRICTION,
    _TORSO_IPOS,
    _ACTION,
    _PREV,
    _Q0,
    _CTRL,
    _BLOCK,
    _ROOT_VEL,
    _TABLE,
    _TORSO,
    _BODY_ORI,
    _SCAN,
    _OBS,
    _PAD,
    _RNG_NEXT,
    _RNG_STATE,
) = range(len(POINTERS))
RNG_COLUMNS = (_RNG_NEXT, _RNG_STATE)

SIZES = ("block", "row", "body_ori", "scan", "obs", "pad", "nu")
"""The sizes the call needs, in order (equal for the robots of one call)."""
_S_BLOCK, _S_ROW, _S_BODY_ORI, _S_SCAN, _S_OBS, _S_PAD, _S_NU = range(len(SIZES))


@numba.njit(cache=True, nogil=True)
def step_robots(
    robots,
    ptr,
    frames,
    owner,
    limit,
    actions,
    offsets,
    scale,
    robot_geoms,
    torso_body,
    fns,
    substeps,
    flags_readout,
    flags_substep,
    sizes,
    last_frame,
    layout,
    soft_half,
    ori_index,
    raster,
    scan_cells,
    grid,
    ref_joint_pos,
    ref_joint_vel,
    obs_plan,
    rc,
    tc,
    noise_at,
    twice,
    half,
    policy_index,
    q_out,
    values_out,
    hits_out,
    rewards_out,
    critic_out,
    policy_out,
):
    """One control step of each robot ``i`` in ``robots`` (module docstring), in order, on its
    model; ``ptr[i]`` its addresses (:data:`POINTERS`), ``frames[i]`` its frame (advanced
    here), ``actions[i]`` its checked action, ``offsets`` the residual offsets per frame (0 rows:
    none); ``owner`` the robot whose fields the model holds now (-1: unknown; the robots of one
    call share one model). Outputs into row ``i`` of ``q_out`` (14), ``values_out`` (9),
    ``hits_out`` (4), ``rewards_out``, ``critic_out``, ``policy_out``. Returns the new owner;
    with ``limit > 0``, -2 when an action has a value outside ``[-limit, limit]`` or NaN
    (checked for all robots first: then nothing is stepped, nothing written)."""
    nj = scale.shape[0]
    step, step1, step2 = fns[0], fns[1], fns[2]
    nrow, nblock = sizes[_S_ROW], sizes[_S_BLOCK]
    ncol = 3 * (robot_geoms.max() + 1) if robot_geoms.shape[0] > 0 else 0
    if limit > 0.0:  # unchecked actions (the single env's fast path): in range, not NaN
        for r in range(robots.shape[0]):
            for j in range(nj):
                x = actions[robots[r], j]
                if not (x >= -limit and x <= limit):
                    return -2
    for r in range(robots.shape[0]):
        i = robots[r]
        p = ptr[i]
        m, d = p[_MODEL], p[_DATA]
        if owner != i:  # Randomizer.apply: this robot's fields into the shared model
            friction_col = f64_array(p[_FRICTION_COL], ncol)
            friction = f64_array(p[_FRICTION], robot_geoms.shape[0])
            for g in range(robot_geoms.shape[0]):
                friction_col[3 * robot_geoms[g]] = friction[g]
            ipos = f64_array(p[_IPOS], 3 * (torso_body + 1))
            torso = f64_array(p[_TORSO_IPOS], 3)
            for k in range(3):
                ipos[3 * torso_body + k] = torso[k]
            owner = i
        action = f64_array(p[_ACTION], nj)
        prev = f64_array(p[_PREV], nj)
        q0 = f64_array(p[_Q0], nj)
        ctrl = f64_array(p[_CTRL], sizes[_S_NU])
        f = frames[i]
        for j in range(nj):
            prev[j] = action[j]
            action[j] = actions[i, j]
        if offsets.shape[0] > 0:  # residual: the equivalent q0-relative action
            for j in range(nj):
                action[j] += offsets[f, j]
        for j in range(nj):  # np.multiply(scale, action, out=ctrl); ctrl += q0
            ctrl[j] = scale[j] * action[j]
        for j in range(nj):
            ctrl[j] += q0[j]
        # Simulation._advance
        if substeps > 1:
            call_model_data(step2, m, d)
            for _ in range(substeps - 2):
                call_model_data(step, m, d)
            call_model_data(step1, m, d)
        store_int32(p[_FLAGS], flags_readout)
        call_model_data(step2, m, d)
        call_model_data(step1, m, d)
        store_int32(p[_FLAGS], flags_substep)
        f = min(f + 1, last_frame)
        frames[i] = f
        rewards_out[i] = step_mdp(
            f64_array(p[_BLOCK], nblock),
            f64_array(p[_ROOT_VEL], 6),
            f64_array(p[_TABLE] + 8 * nrow * f, nrow),
            layout,
            soft_half,
            action,
            prev,
            ori_index,
            raster,
            scan_cells,
            grid,
            f64_array(p[_TORSO], 12),
            f64_array(p[_BODY_ORI], sizes[_S_BODY_ORI]),
            f64_array(p[_SCAN], sizes[_S_SCAN]),
            ref_joint_pos[f],
            ref_joint_vel[f],
            q0,
            obs_plan,
            f32_array(p[_OBS], sizes[_S_OBS]),
            f >= last_frame,
            rc,
            tc,
            f32_array(p[_PAD], sizes[_S_PAD]),
            noise_at,
            twice,
            half,
            p[_RNG_NEXT],
            p[_RNG_STATE],
            policy_index,
            q_out[i],
            values_out[i],
            hits_out[i],
            critic_out[i],
            policy_out[i],
        )
    return owner


def robot_pointers(env) -> tuple[np.ndarray, tuple] | None:
    """``(addresses (len(POINTERS),) int64, keep-alive)`` of ``env``'s arrays for
    :func:`step_robots`, or None when the env's step cannot run compiled (not the default MDP's
    one-call shape, a control that is not the whole ``ctrl``, MuJoCo's library or the model's
    flags not found). The generator columns are filled by the caller (they change with a seeded
    reset)."""
    if not mjcall.available() or env._fused_step is None or env._ctrl is None:
        return None
    if env._flags_address is None:
        return None
    m, d, rz = env.model, env.data, env.randomizer
    pad = env._fused_step[0]
    arrays = (
        m.geom_friction,
        m.body_ipos,
        rz.friction,
        rz.torso_ipos,
        env.action,
        env.prev_action,
        env.default_joint_pos,
        env._ctrl,
        env._block,
        env._root_vel,
        env._ref_table,
        env._torso_frame,
        env.body_ori_b,
        env.height_scan_values,
        env._obs_buffer,
        pad,
    )
    try:
        addresses = [mjcall.address(a) for a in arrays]
    except ValueError:
        return None
    row = np.array([m._address, d._address, env._flags_address, *addresses, 0, 0], np.int64)
    return row, arrays


def robot_sizes(env) -> np.ndarray:
    """The :data:`SIZES` of ``env``'s arrays."""
    return np.array(
        [
            env._block.size,
            env._ref_table.shape[1],
            env.body_ori_b.size,
            env.height_scan_values.size,
            env._obs_buffer.size,
            env._fused_step[0].size,
            env.model.nu,
        ],
        np.int64,
    )


def shared_arguments(env) -> tuple:
    """The arguments of :func:`step_robots` that are equal for the robots of one batch (from
    ``env``; a batch checks its robots against them with :func:`same_shared`)."""
    pad, at, twice, half, index, _draw, rc, tc = env._fused_step
    offsets = env._action_offset if env._action_offset is not None else np.zeros((0, 0))
    return (
        np.ascontiguousarray(offsets, dtype=np.float64),
        np.ascontiguousarray(env.action_scale, dtype=np.float64),
        np.ascontiguousarray(env.randomizer.robot_geoms, dtype=np.int64),
        int(env.randomizer.torso_body),
        mjcall.STEP_FUNCTIONS,
        int(env.cfg.decimation),
        int(env._flags_readout),
        int(env._flags_substep),
        robot_sizes(env),
        int(env._last_frame),
        env._kernel_layout,
        env.soft_joint_half,
        env._ori_index,
        env._raster_flat,
        env._scan_cells,
        env._kernel_grid,
        env.ref.joint_pos_horizon,
        env.ref.joint_vel_horizon,
        env._obs_plan,
        rc,
        tc,
        int(at),
        twice,
        half,
        index,
    )


def same_shared(a: tuple, b: tuple) -> bool:
    """Whether two robots' :func:`shared_arguments` are equal (so one call can step both)."""
    for x, y in zip(a, b, strict=True):
        if x is y:
            continue
        if isinstance(x, np.ndarray):
            if not (
                isinstance(y, np.ndarray)
                and x.dtype == y.dtype
                and x.shape == y.shape
                and np.array_equal(x, y)
            ):
                return False
        elif x != y:
            return False
    return True


class CompiledStep:
    """The env's side of :func:`step_robots` (a mixin of
    :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv`): its address row and shared arguments
    (:meth:`_build_compiled_step`), whether a step can run compiled (:meth:`_compiled_ready`) and
    the single env's compiled step (:meth:`_step_compiled`)."""

    def _build_compiled_step(self) -> None:
        """``_compiled``: ``(address row (1, P), shared arguments, keep-alive)`` or None (the step
        runs in Python, ``MeshMimicEnv._step``)."""
        self._compiled = None
        if os.environ.get("MESHMIMIC_COMPILED_STEP", "1") == "0" or not mjcall.available():
            return
        self._flags_address = mjcall.disableflags_address(self.model)
        made = robot_pointers(self)
        if made is None:
            return
        row, keep = made
        self._compiled = (row.reshape(1, -1), shared_arguments(self), keep)
        self._compiled_rng = None  # the generator whose pointers the row holds
        self._compiled_frame = np.zeros(1, np.int64)
        self._compiled_rewards = np.zeros(1)

    def _compiled_ready(self, row: np.ndarray) -> bool:
        """Whether this robot's next step can run compiled (no push is due: a push draws from
        the NumPy generator in Python), with the generator's pointers refreshed in ``row``."""
        if self.data.time >= self.randomizer.next_push_time:
            return False
        if self._fused_step[5] is not None:  # noise: the call draws from the generator
            rng = self.np_random
            if rng is not self._compiled_rng:  # a seeded reset made a new generator
                nxt, state, keep = fused.rng_pointers(rng)
                row[_RNG_NEXT], row[_RNG_STATE] = nxt, state
                self._compiled_rng, self._compiled_rng_keep = rng, keep
        return True

    def _step_compiled(self, action: np.ndarray, limit: float = 0.0):
        """The single env's step of a checked action by :func:`step_robots` (``_compiled`` set,
        :meth:`_compiled_ready` true): the same observation, reward, flags and ``info`` as
        ``_physics_half`` then ``_evaluate_fused``. With ``limit`` (an unchecked float ``(29,)``
        array): None, nothing done, when a value is outside the action space or NaN (the caller
        checks and clips it then, ``check_action``)."""
        rows, shared, _ = self._compiled
        np_, nc = self._fused_sizes
        policy, critic = np.empty(np_, np.float32), np.empty(nc, np.float32)
        values, hits = self._fused_values, self._fused_hits
        frame = self._compiled_frame
        frame[0] = self.frame
        owner = 0 if self._slot.owner is self else -1  # -1: write this robot's fields first
        done = step_robots(
            _ONE,
            rows,
            frame,
            owner,
            limit,
            action.reshape(1, -1),
            *shared,
            self._q.reshape(1, -1),
            values.reshape(1, -1),
            hits.reshape(1, -1),
            self._compiled_rewards,
            critic.reshape(1, -1),
            policy.reshape(1, -1),
        )
        if done == -2:
            return None
        self._slot.owner = self
        self.frame = f = int(frame[0])
        h = hits.tolist()
        terminated, truncated = self.term_manager.record(self, h)
        info = dict(
            zip(
                self.term_manager.info_keys,
                [f, *values.tolist(), *self._q.tolist()[:8], *h],
                strict=True,
            )
        )
        take, group = self._fused_groups
        obs = (
            {take: policy, group: critic}
            if self._fused_policy_first
            else {
                group: critic,
                take: policy,
            }
        )
        return obs, self._compiled_rewards.item(0), terminated, truncated, info


_ONE = np.zeros(1, np.int64)  # the robot list of a single env's call
