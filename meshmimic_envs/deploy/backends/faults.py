"""Fault injection between a backend and the controller (bench tests of the safety layer).

:class:`FaultInjector` wraps any backend (the in-process lockstep simulator or the DDS backend)
and, from a given time on (the backend's clock), corrupts the states it hands out, makes the
backend raise, or stalls it. Commands pass through unchanged unless ``send_raise`` is injected.

Kinds (``inject(kind, at, **params)``):

- ``stale``: the state stops updating (stamp and all);
- ``drop``: no state at all;
- ``freeze_tick``: the state's values and tick stop changing but it keeps arriving with fresh
  stamps (a frozen state re-published);
- ``tick_jump``: ``by`` is added to every tick (negative: backwards; large: a future tick);
- ``stamp_ahead``: ``by`` s added to every receive stamp (a stamp from the future);
- ``nan``: ``field[index]`` becomes NaN;
- ``value``: ``field`` is replaced by ``value`` as given (wrong shapes, dtypes, quaternions,
  torques; nothing is converted);
- ``joint_offset``: ``offset`` rad added to the encoder of ``joint``;
- ``stuck``: the encoders of ``joints`` (names; None: all) keep the reading they had at ``at``;
- ``raise``: ``latest_state()`` raises ``error`` (default a ``RuntimeError``);
- ``send_raise``: ``send()`` raises ``error`` for the next ``times`` calls (default 1);
- ``stall``: ``sleep_until`` blocks for ``seconds`` of wall time, once (the loop stalls).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from meshmimic_envs.deploy.observation import RobotState
from meshmimic_envs.errors import NameNotFound
from meshmimic_envs.robots import g1

KINDS = (
    "stale",
    "drop",
    "freeze_tick",
    "tick_jump",
    "stamp_ahead",
    "nan",
    "value",
    "joint_offset",
    "stuck",
    "raise",
    "send_raise",
    "stall",
)


def freeze_joints(joint_pos: np.ndarray, frozen_joint_pos: np.ndarray, joints=None) -> np.ndarray:
    """``joint_pos`` (29,) with the named ``joints`` (all when None) held at
    ``frozen_joint_pos``: the reading of stuck encoders (a new array)."""
    idx = (
        np.arange(len(g1.JOINT_NAMES))
        if joints is None
        else np.array([g1.joint_index(j) for j in joints])
    )
    q = np.array(joint_pos, copy=True)
    q[idx] = frozen_joint_pos[idx]
    return q


class InjectedFault(RuntimeError):
    """What ``raise``/``send_raise`` raise by default."""


class FaultInjector:
    """A backend that corrupts the states of ``inner`` from ``at`` (backend clock, s) on."""

    def __init__(self, inner):
        self.inner = inner
        self.name = f"{getattr(inner, 'name', type(inner).__name__)}+faults"
        self._fault: tuple[str, float, dict] | None = None
        self._frozen: RobotState | None = None
        self._send_failures = 0
        self._stalled = False
        self.fault_seen_at: float | None = None
        """Backend time at which the first corrupted state was handed out, s."""

    def __getattr__(self, name):  # clock, wait_for_state, counters: the inner backend's
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def inject(self, kind: str, at: float, **params) -> None:
        """Inject fault ``kind`` from backend time ``at`` on (see the module docstring)."""
        if kind not in KINDS:
            raise NameNotFound("fault", kind, KINDS)
        self._fault, self._frozen, self.fault_seen_at = (kind, at, params), None, None
        self._stalled = False
        if kind == "send_raise":
            self._send_failures = int(params.get("times", 1))

    def clear(self) -> None:
        """No fault from now on."""
        self._fault, self._frozen, self._send_failures = None, None, 0

    def now(self) -> float:
        return self.inner.now()

    def _active(self) -> tuple[str, dict] | None:
        if self._fault is None or self.inner.now() < self._fault[1]:
            return None
        return self._fault[0], self._fault[2]

    def latest_state(self) -> RobotState | None:
        state = self.inner.latest_state()
        active = self._active()
        if active is None or state is None or active[0] in ("send_raise", "stall"):
            return state
        kind, p = active
        if self.fault_seen_at is None:
            self.fault_seen_at = self.inner.now()
        if kind == "raise":
            raise p.get("error", InjectedFault("injected latest_state() failure"))
        if kind == "stale":
            if self._frozen is None:
                self._frozen = state
            return self._frozen
        if kind == "drop":
            return None
        if kind == "freeze_tick":
            if self._frozen is None:
                self._frozen = state
            return replace(self._frozen, stamp=state.stamp, torso_stamp=state.torso_stamp)
        if kind == "tick_jump":
            return replace(state, tick=state.tick + int(p["by"]))
        if kind == "stamp_ahead":
            return replace(state, stamp=state.stamp + float(p["by"]))
        if kind == "nan":
            field = p.get("field", "joint_pos")
            value = np.array(getattr(state, field), dtype=np.float64)
            value[p.get("index", 0)] = np.nan
            return replace(state, **{field: value})
        if kind == "value":
            return replace(state, **{p["field"]: p["value"]})
        if kind == "stuck":
            if self._frozen is None:
                self._frozen = state
            q = freeze_joints(state.joint_pos, self._frozen.joint_pos, p.get("joints"))
            return replace(state, joint_pos=q)
        q = state.joint_pos.copy()  # joint_offset
        q[g1.joint_index(p["joint"])] += p["offset"]
        return replace(state, joint_pos=q)

    def send(self, cmd) -> None:
        active = self._active()
        if active is not None and active[0] == "send_raise" and self._send_failures > 0:
            self._send_failures -= 1
            if self.fault_seen_at is None:
                self.fault_seen_at = self.inner.now()
            raise active[1].get("error", InjectedFault("injected send() failure"))
        self.inner.send(cmd)

    def sleep_until(self, t: float) -> None:
        active = self._active()
        if active is not None and active[0] == "stall" and not self._stalled:
            self._stalled = True
            self.fault_seen_at = self.inner.now()
            time.sleep(float(active[1].get("seconds", 1.0)))
        self.inner.sleep_until(t)

    def close(self) -> None:
        self.inner.close()
