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
