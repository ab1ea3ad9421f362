"""Fault injection between a backend and the controller (bench tests of the safety layer).

:class:`FaultInjector` wraps any backend and, from a given time on, freezes the state it hands out
(a stale state), replaces a state field with NaN, offsets a joint encoder (a joint-limit breach), or
drops states altogether. Commands pass through unchanged.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from meshmimic_envs.deploy.observation import RobotState
from meshmimic_envs.robots import g1


class FaultInjector:
    """A backend that corrupts the states of ``inner`` from ``at`` (backend clock, s) on."""

    def __init__(self, inner):
        self.inner = inner
        self.name = f"{getattr(inner, 'name', type(inner).__name__)}+faults"
        self._fault: tuple[str, float, dict] | None = None
        self._frozen: RobotState | None = None

    def inject(self, kind: str, at: float, **params) -> None:
        """``kind``: ``stale`` (the state stops updating), ``nan`` (``field`` becomes NaN),
        ``joint_offset`` (``joint`` name, ``offset`` rad added to its encoder), ``drop`` (no state
        at all)."""
        if kind not in ("stale", "nan", "joint_offset", "drop"):
            from meshmimic_envs.errors import NameNotFound

            raise NameNotFound("fault", kind, ("stale", "nan", "joint_offset", "drop"))
        self._fault, self._frozen = (kind, at, params), None

    def now(self) -> float:
        return self.inner.now()

    def latest_state(self) -> RobotState | None:
        state = self.inner.latest_state()
        if self._fault is None or state is None or self.inner.now() < self._fault[1]:
            return state
        kind, _, p = self._fault
        if kind == "stale":
            if self._frozen is None:
                self._frozen = state
            return self._frozen
        if kind == "drop":
            return None
        if kind == "nan":
            field = p.get("field", "joint_pos")
            value = np.array(getattr(state, field), dtype=np.float64)
            value[p.get("index", 0)] = np.nan
            return replace(state, **{field: value})
        q = state.joint_pos.copy()
        q[g1.joint_index(p["joint"])] += p["offset"]
        return replace(state, joint_pos=q)

    def send(self, cmd) -> None:
        self.inner.send(cmd)

    def sleep_until(self, t: float) -> None:
        self.inner.sleep_until(t)

    def close(self) -> None:
        self.inner.close()
