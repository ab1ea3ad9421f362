"""The reward and termination managers of the tracking env: the configured terms as plans, run
each step through the fused default path (``terms/fused.py``) or term by term."""

from __future__ import annotations

from typing import Any

import numpy as np

from meshmimic_envs.envs.observation_manager import _bind
from meshmimic_envs.envs.terms import fused


class TermManagers:
    """The reward and termination part of :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv` (a
    mixin over its attributes): :meth:`_evaluate` turns the step's quantities into the reward,
    ``info``, ``terminated`` and ``truncated`` and returns them with the observation."""

    def _build_term_plans(self) -> None:
        """The reward and termination terms of ``cfg`` as ``(info key, weight or time_out,
        term(env))`` plans, the default terms' constants (``terms/fused.py``; None for other
        configs) and the ``info`` keys of a step."""
        cfg = self.cfg
        self._error_keys = ["error_" + k for k in self.errors]
        self._reward_plan = [
            ("reward_" + k, t.weight, _bind(t.func, t.params)) for k, t in cfg.rewards.items()
        ]
        self._termination_plan = [
            ("termination_" + k, t.time_out, _bind(t.func, t.params))
            for k, t in cfg.terminations.items()
        ]
        self._reward_constants = fused.reward_constants(cfg.rewards)
        self._termination_constants = fused.termination_constants(cfg.terminations)
        self._info_keys = (
            "frame",
            *(key for key, _, _ in self._reward_plan),
            *self._error_keys,
            *(key for key, _, _ in self._termination_plan),
        )

    def _build_fused_step(self) -> None:
        """``_fused_step``: the arguments of the one-call step (:meth:`_mdp_step`,
        ``terms/fused.step_mdp``) when the config is the default MDP's shape: the default reward
        and termination functions (``fused.reward_constants``), a critic group the step kernel
        writes and a policy group taken from it (the observation manager's kernel path); else
        None (the step runs the parts one by one)."""
        self._fused_step = None
        rc, tc = self._reward_constants, self._termination_constants
        group = self._obs_kernel_group
        if rc is None or tc is None or group is None or len(self._obs_gather) != 2:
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
        self._fused_step = (
            pad,
            int(at),
            twice,
            half,
            np.ascontiguousarray(index, dtype=np.int64),
            draw,
            np.array(rc, dtype=np.float64),
            np.array(tc, dtype=np.float64),
        )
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
        terminated = h[0] or h[1] or h[2]
        truncated = h[3] and not terminated
        if terminated or truncated:
            self.sampler.record(self.frame, failed=terminated)
        info = dict(
            zip(
                self._info_keys,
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
