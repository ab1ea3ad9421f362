"""The reward and termination manager of the tracking env: :class:`TermManager`, an object that
owns its state (the configured terms as plans, the default terms' constants, the ``info`` keys)
and turns a step's quantities into the reward, the flags and ``info``, through the fused default
path (``terms/fused.py``) or term by term; :class:`TermManagers`, the env's side of it (the
one-call step of the default MDP, which also needs the observation manager's layout)."""

from __future__ import annotations

from typing import Any

import numpy as np

from meshmimic_envs.envs import kernel
from meshmimic_envs.envs.observation_manager import _bind
from meshmimic_envs.envs.terms import fused

ERROR_KEYS = tuple("error_" + k for k in kernel.OUTPUTS[:8])
"""The ``info`` keys of the eight tracking errors (``env.errors``' order)."""


class TermManager:
    """The reward and termination terms of a config, compiled once (``cfg.rewards``,
    ``cfg.terminations``); one per robot, shared by nothing else.

    Attributes: ``reward_plan`` and ``termination_plan`` (``(info key, weight or time_out,
    term(env))``), ``reward_constants`` and ``termination_constants`` (the default terms'
    constants, ``terms/fused.py``; None for other configs), their float64 arrays ``rc``, ``tc``
    (the compiled paths' inputs), ``info_keys`` (a step's ``info`` keys, in order)."""

    def __init__(self, cfg):
        self.reward_plan = [
            ("reward_" + k, t.weight, _bind(t.func, t.params)) for k, t in cfg.rewards.items()
        ]
        self.termination_plan = [
            ("termination_" + k, t.time_out, _bind(t.func, t.params))
            for k, t in cfg.terminations.items()
        ]
        self.reward_constants = fused.reward_constants(cfg.rewards)
        self.termination_constants = fused.termination_constants(cfg.terminations)
        self.fused = self.reward_constants is not None and self.termination_constants is not None
        self.rc = self.tc = None
        if self.fused:
            self.rc = np.array(self.reward_constants, dtype=np.float64)
            self.tc = np.array(self.termination_constants, dtype=np.float64)
        self.info_keys = (
            "frame",
            *(key for key, _, _ in self.reward_plan),
            *ERROR_KEYS,
            *(key for key, _, _ in self.termination_plan),
        )

    def evaluate(self, env) -> tuple[float, bool, bool, dict[str, Any]]:
        """``(reward, terminated, truncated, info)`` of ``env``'s last step (its step kernel's
        quantities): the default terms in one call each (``fused.default_rewards``,
        ``fused.default_terminations``) or, for other configs, each term in turn; an ended
        episode is recorded in ``env.sampler``."""
        if not self.fused:
            return self.evaluate_terms(env)
        values = fused.default_rewards(env, self.reward_constants)
        reward = 0.0
        for value in values:  # in config order, as evaluate_terms adds them
            reward += value
        hits = fused.default_terminations(env, self.termination_constants)
        terminated = hits[0] or hits[1] or hits[2]
        truncated = hits[3] and not terminated
        if terminated or truncated:
            env.sampler.record(env.frame, failed=terminated)
        info = dict(
            zip(self.info_keys, [env.frame, *values, *env.errors.values(), *hits], strict=True)
        )
        return reward, terminated, truncated, info

    def evaluate_terms(self, env) -> tuple[float, bool, bool, dict[str, Any]]:
        """:meth:`evaluate` for any config: each term called in turn."""
        info: dict[str, Any] = {"frame": env.frame}
        reward = 0.0
        for key, weight, term in self.reward_plan:
            value = weight * term(env)
            info[key] = value
            reward += value
        info.update(zip(ERROR_KEYS, env.errors.values(), strict=True))
        terminated = truncated = False
        for key, time_out, term in self.termination_plan:
            hit = bool(term(env))
            info[key] = hit
            if time_out:
                truncated |= hit
            else:
                terminated |= hit
        truncated = truncated and not terminated
        if terminated or truncated:
            env.sampler.record(env.frame, failed=terminated)
        return reward, terminated, truncated, info

    def record(self, env, hits: list[bool]) -> tuple[bool, bool]:
        """``(terminated, truncated)`` of the compiled path's hits (``fused.default_terms_into``);
        an ended episode is recorded in ``env.sampler``."""
        terminated = hits[0] or hits[1] or hits[2]
        truncated = hits[3] and not terminated
        if terminated or truncated:
            env.sampler.record(env.frame, failed=terminated)
        return terminated, truncated


class TermManagers:
    """The env's side of its :class:`TermManager` (``env.term_manager``; a mixin of
    :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv`): the one-call step of the default MDP
    (:meth:`_build_fused_step`, :meth:`_evaluate_fused`) and :meth:`_evaluate`, which returns
    the manager's reward, flags and ``info`` with the observation."""

    def _build_term_plans(self) -> None:
        """The robot's :class:`TermManager` (``self.term_manager``)."""
        self.term_manager = TermManager(self.cfg)

    def _build_fused_step(self) -> None:
        """``_fused_step``: the arguments of the one-call step (:meth:`_mdp_step`,
        ``terms/fused.step_mdp``) when the config is the default MDP's shape: the default reward
        and termination functions (``TermManager.fused``), a critic group the step kernel writes
        and a policy group taken from it (the observation manager's kernel path); else None (the
        step runs the parts one by one)."""
        self._fused_step = None
        self._rng_bound = self._rng_pointers = None  # the generator whose C pointers the call uses
        tm = self.term_manager
        group = self._obs_kernel_group
        if not tm.fused or group is None or len(self._obs_gather) != 2:
            return
        if len(self._obs_take) != 1 or self._obs_take[0][1] != group:
            return
        take, _, index, pad = self._obs_take[0]
        size = self.observation_space[take].shape[0]
        if type(index) is slice:
            index = np.arange(index.start, index.stop)
        empty = np.zeros(0, np.float32)
        if pad is None:  # no noise: adding -0.0 leaves every float as it is
            pad, at, twice, half, draw = np.full(size, -0.0, np.float32), 0, empty, empty, None
        else:
            span, twice, half = self._obs_noise[take]
            at, draw = span.start, pad[span]
        index = np.ascontiguousarray(index, dtype=np.int64)
        self._fused_step = (pad, int(at), twice, half, index, draw, tm.rc, tm.tc)
        self._fused_groups = (take, group)  # policy, critic
        self._fused_policy_first = list(self._obs_gather).index(take) == 0
        self._fused_sizes = (size, self.observation_space[group].shape[0])
        self._fused_values = np.zeros(9)
        self._fused_hits = np.zeros(4, np.bool_)

    def _evaluate_fused(self):
        """:meth:`_evaluate` of a step whose physics ran (``_physics_half``), by one
        :meth:`_mdp_step`: the same observation, reward, flags and ``info``."""
        np_, nc = self._fused_sizes
        policy, critic = np.empty(np_, np.float32), np.empty(nc, np.float32)
        values, hits = self._fused_values, self._fused_hits
        reward = self._mdp_step(critic, policy, values, hits)
        h = hits.tolist()
        terminated, truncated = self.term_manager.record(self, h)
        info = dict(
            zip(
                self.term_manager.info_keys,
                [self.frame, *values.tolist(), *self._q.tolist()[:8], *h],
                strict=True,
            )
        )
        take, group = self._fused_groups
        if self._fused_policy_first:
            obs = {take: policy, group: critic}
        else:
            obs = {group: critic, take: policy}
        return obs, reward, terminated, truncated, info

    def _evaluate(self):
        reward, terminated, truncated, info = self.term_manager.evaluate(self)
        return self._observe(), reward, terminated, truncated, info

    def _evaluate_terms(self):
        """:meth:`_evaluate` term by term, whatever the config."""
        reward, terminated, truncated, info = self.term_manager.evaluate_terms(self)
        return self._observe(), reward, terminated, truncated, info

    def reward_terms(self) -> dict[str, float]:
        """The unweighted reward terms at the current state (for analysis and tests)."""
        return {name: float(t.func(self, **t.params)) for name, t in self.cfg.rewards.items()}

    def termination_terms(self) -> dict[str, bool]:
        """Each termination term at the current state."""
        return {name: bool(t.func(self, **t.params)) for name, t in self.cfg.terminations.items()}
