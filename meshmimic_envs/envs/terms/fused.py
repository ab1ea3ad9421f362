"""The fast path of the default MDP: all reward terms of :func:`~meshmimic_envs.envs.config.
reward_terms` in one function and all termination terms of :func:`~meshmimic_envs.envs.config.
termination_terms` in another, on Python floats.

The term functions of :mod:`.rewards` and :mod:`.terminations` stay the definition (configs name
them, :meth:`~meshmimic_envs.envs.tracking.MeshMimicEnv.reward_terms` calls them, a config with
any other term runs them one by one). Per step, a loop of ~13 small calls costs more than their
arithmetic; so when a config holds exactly the default term functions in the default order (any
weights, stds, thresholds and names), the env calls :func:`default_rewards` and
:func:`default_terminations` instead. Both give the same floats, bit for bit, as the term
functions (the same operations in the same order; ``tests/test_env_step.py`` compares the two
paths step by step)."""

from __future__ import annotations

import ctypes
import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from meshmimic_envs.envs.kernel import read_step_raw
from meshmimic_envs.envs.terms import rewards as rew
from meshmimic_envs.envs.terms import terminations as term

DEFAULT_REWARD_FUNCS = (
    rew.anchor_pos_error_exp,
    rew.anchor_ori_error_exp,
    rew.body_pos_error_exp,
    rew.body_ori_error_exp,
    rew.body_lin_vel_error_exp,
    rew.body_ang_vel_error_exp,
    rew.action_rate_l2,
    rew.joint_pos_limits,
    rew.undesired_contacts,
)
"""The reward term functions :func:`default_rewards` computes, in its order."""

DEFAULT_TERMINATION_FUNCS = (
    term.bad_anchor_pos_z,
    term.bad_anchor_ori,
    term.bad_ee_pos_z,
    term.time_out,
)
"""The termination term functions :func:`default_terminations` computes, in its order (the last
one truncates)."""


def reward_constants(terms) -> tuple[float, ...] | None:
    """``(w_1, std_1^2, ..., w_6, std_6^2, w_7, w_8, w_9)`` of a config's reward terms (name ->
    ``RewardTermCfg``) when they are the default functions in the default order, else None."""
    terms = list(terms.values())
    if tuple(t.func for t in terms) != DEFAULT_REWARD_FUNCS:
        return None
    if any(set(t.params) != {"std"} for t in terms[:6]) or any(t.params for t in terms[6:]):
        return None
    out: list[float] = []
    for t in terms[:6]:
        out += [float(t.weight), t.params["std"] ** 2]  # the terms' own ``std**2``
    return (*out, *(float(t.weight) for t in terms[6:]))


def termination_constants(terms) -> tuple[float, float, float] | None:
    """The three thresholds of a config's termination terms when they are the default functions
    in the default order (``time_out`` the only time-out), else None."""
    terms = list(terms.values())
    if tuple(t.func for t in terms) != DEFAULT_TERMINATION_FUNCS:
        return None
    if [t.time_out for t in terms] != [False, False, False, True] or terms[3].params:
        return None
    if any(set(t.params) != {"threshold"} for t in terms[:3]):
        return None
    return tuple(float(t.params["threshold"]) for t in terms[:3])


def default_rewards(env, c: tuple[float, ...]) -> list[float]:
    """The nine weighted default reward terms, ``weight * term``, in config order; ``c`` from
    :func:`reward_constants`. Reads ``env.errors``, ``env.action_rate_sq``,
    ``env.joint_limit_excess`` and ``env.undesired_contact_count`` (the step kernel's,
    ``envs/kernel.py``)."""
    e, exp = env.errors, math.exp
    return [
        c[0] * exp(-e["anchor_pos"] / c[1]),
        c[2] * exp(-e["anchor_ori"] / c[3]),
        c[4] * exp(-e["body_pos"] / c[5]),
        c[6] * exp(-e["body_ori"] / c[7]),
        c[8] * exp(-e["body_lin_vel"] / c[9]),
        c[10] * exp(-e["body_ang_vel"] / c[11]),
        c[12] * env.action_rate_sq,
        c[13] * env.joint_limit_excess,
        c[14] * float(env.undesired_contact_count),
    ]


def default_terminations(env, c: tuple[float, float, float]) -> list[bool]:
    """``[bad_anchor_pos_z, bad_anchor_ori, bad_ee_pos_z, time_out]`` with the thresholds ``c``
    (:func:`termination_constants`), from the step kernel's ``|z^ref_a - z_a|``, ``|R^ref_a[2, 2]
    - R_a[2, 2]|`` and ``max_e |z^ref_e - z_e|`` (``envs/kernel.py``)."""
    return [
        env._anchor_z_error > c[0],
        env._gravity_z_error > c[1],
        env._ee_z_error > c[2],
        env.frame >= env._last_frame,
    ]


@numba.njit(cache=True, nogil=True)
def default_terms_into(q, at_end, rc, tc, values, hits):
    """One robot's row of :func:`batch_default_terms`: the weighted terms into ``values (9,)``,
    the termination hits into ``hits (4,)``; returns their sum. ``q (14,)`` its step quantities."""
    for k in range(6):  # anchor_pos .. body_ang_vel: w * exp(-error / std^2)
        values[k] = rc[2 * k] * math.exp(-q[k] / rc[2 * k + 1])
    values[6] = rc[12] * q[8]  # action rate
    values[7] = rc[13] * q[9]  # soft joint-limit excess
    values[8] = rc[14] * q[10]  # undesired contacts
    total = 0.0
    for k in range(9):
        total += values[k]
    hits[0] = q[12] > tc[0]  # bad_anchor_pos_z
    hits[1] = q[13] > tc[1]  # bad_anchor_ori
    hits[2] = q[11] > tc[2]  # bad_ee_pos_z
    hits[3] = at_end  # time_out
    return total


@numba.njit(cache=True, nogil=True)
def batch_default_terms(q, at_end, rc, tc):
    """:func:`default_rewards`, their sum and :func:`default_terminations` of M robots in one
    call: ``q (M, 14)`` their :class:`~meshmimic_envs.envs.kernel.StepQuantities` rows, ``at_end
    (M,)`` whether each is at the clip's last frame, ``rc`` and ``tc`` the constants of
    :func:`reward_constants` and :func:`termination_constants`. Returns ``values (M, 9)`` (the
    weighted terms), ``reward (M,)`` (their sum in config order) and ``hits (M, 4)``. The same
    operations in the same order as the two functions (``math.exp`` is the C library's in both),
    so each robot's floats equal a single env's bit for bit (``tests/test_vector.py``)."""
    m = q.shape[0]
    values = np.empty((m, 9))
    reward = np.empty(m)
    hits = np.empty((m, 4), np.bool_)
    for i in range(m):
        reward[i] = default_terms_into(q[i], at_end[i], rc, tc, values[i], hits[i])
    return values, reward, hits


@intrinsic
def _next_uint32(typingctx, fn, state):
    """``fn(state)``: a NumPy bit generator's ``next_uint32`` called through its C function
    pointer (``bit_generator.ctypes.next_uint32``, ``.state_address``, as integers)."""
    sig = types.uint32(types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(32), [cgutils.voidptr_t])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(f, [builder.inttoptr(args[1], cgutils.voidptr_t)])

    return sig, codegen


def rng_pointers(rng: np.random.Generator) -> tuple[int, int, object]:
    """``(next_uint32 address, state address, keep-alive)`` of ``rng``'s bit generator, for the
    draws :func:`step_mdp` makes (hold the third item as long as the addresses are used)."""
    ct = rng.bit_generator.ctypes
    return ctypes.cast(ct.next_uint32, ctypes.c_void_p).value, ct.state_address, ct


@numba.njit(cache=True, nogil=True)
def step_mdp(
    s,
    root_vel,
    row,
    layout,
    soft_half,
    action,
    prev_action,
    ori_index,
    raster,
    scan_cells,
    grid,
    torso_out,
    body_ori_out,
    scan_out,
    ref_joint_pos,
    ref_joint_vel,
    default_joint_pos,
    obs_plan,
    obs_buffer,
    at_end,
    rc,
    tc,
    pad,
    noise_at,
    twice,
    half,
    rng_next,
    rng_state,
    policy_index,
    q_out,
    values_out,
    hits_out,
    critic_out,
    policy_out,
):
    """The whole MDP side of a step of the default config in one call, what the env's step
    kernel, :func:`default_rewards`, :func:`default_terminations` and the observation manager's
    kernel path do one after another: :func:`~meshmimic_envs.envs.kernel.read_step_raw` (its
    arguments first; the critic group into ``obs_buffer``), its quantities into ``q_out (14,)``,
    the weighted rewards into ``values_out (9,)`` and the hits into ``hits_out (4,)``
    (:func:`default_terms_into`), the critic group copied into ``critic_out`` and the policy
    group ``critic[policy_index] + pad`` into ``policy_out``, where ``pad`` (float32, ``-0.0``
    outside the noisy span) gets ``twice * u - half`` at ``noise_at .. noise_at + len(twice)``
    (the observation manager's float32 operations in its order), ``u`` the robot generator's
    next ``len(twice)`` float32 uniforms, drawn here through its bit generator's C pointers
    (``rng_next``, ``rng_state``: :func:`rng_pointers`) as NumPy's ``Generator.random(n,
    dtype=float32)`` draws them, ``(next_uint32 >> 8) * 2^-24``: the same stream, without the
    GIL and NumPy's call. Returns the reward (the terms' sum in config order). The same
    floats as the separate calls, bit for bit (``tests/test_vector.py``, ``tests/test_env_step``);
    the batch calls it for each robot in its worker thread, so the MDP runs beside the other
    workers' physics, without the GIL."""
    q = read_step_raw(
        s,
        root_vel,
        row,
        layout,
        soft_half,
        action,
        prev_action,
        ori_index,
        raster,
        scan_cells,
        grid,
        torso_out,
        body_ori_out,
        scan_out,
        ref_joint_pos,
        ref_joint_vel,
        default_joint_pos,
        obs_plan,
        obs_buffer,
    )
    for k in range(14):
        q_out[k] = q[k]
    reward = default_terms_into(q_out, at_end, rc, tc, values_out, hits_out)
    for i in range(obs_buffer.shape[0]):
        critic_out[i] = obs_buffer[i]
    scale = np.float32(1.0 / 16777216.0)
    for k in range(twice.shape[0]):  # U(-n, n) = 2 n U(0, 1) - n, in float32
        u = np.float32(_next_uint32(rng_next, rng_state) >> np.uint32(8)) * scale
        u = twice[k] * u
        pad[noise_at + k] = u - half[k]
    for j in range(policy_index.shape[0]):
        policy_out[j] = critic_out[policy_index[j]] + pad[j]
    return reward
