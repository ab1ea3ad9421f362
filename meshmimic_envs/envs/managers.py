"""The reward and termination managers of the tracking env: the configured terms as plans, run
each step through the fused default path (``terms/fused.py``) or term by term."""

from __future__ import annotations

from typing import Any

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
