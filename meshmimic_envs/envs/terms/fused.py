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

import math

import numba
import numpy as np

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
        for k in range(6):  # anchor_pos .. body_ang_vel: w * exp(-error / std^2)
            values[i, k] = rc[2 * k] * math.exp(-q[i, k] / rc[2 * k + 1])
        values[i, 6] = rc[12] * q[i, 8]  # action rate
        values[i, 7] = rc[13] * q[i, 9]  # soft joint-limit excess
        values[i, 8] = rc[14] * q[i, 10]  # undesired contacts
        total = 0.0
        for k in range(9):
            total += values[i, k]
        reward[i] = total
        hits[i, 0] = q[i, 12] > tc[0]  # bad_anchor_pos_z
        hits[i, 1] = q[i, 13] > tc[1]  # bad_anchor_ori
        hits[i, 2] = q[i, 11] > tc[2]  # bad_ee_pos_z
        hits[i, 3] = at_end[i]  # time_out
    return values, reward, hits
