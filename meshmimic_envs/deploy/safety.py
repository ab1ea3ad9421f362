"""The safety layer: command clamps, and the checks that send the controller to damping mode.

Clamps (applied to every command, counted, never fatal):

- position: the PD target stays inside the joint range shrunk by ``target_margin`` rad;
- velocity: the target moves at most ``VELOCITY_LIMIT * velocity_limit_factor * dt`` per command;
- torque: the target is moved so that ``|kp (q* - q) - kd dq| <= EFFORT_LIMIT *
  torque_limit_factor``, i.e. ``q*`` is clamped to ``q + (kd dq +- tau_max) / kp``.

Faults (any one switches to damping within the command tick it is seen in):

- ``stale_state``: the newest state is older than ``stale_timeout_s`` (lost or late LowState
  messages);
- ``non_finite``: a NaN or inf in the state or the observation;
- ``joint_limit``: a joint outside its range by more than ``joint_limit_margin`` rad;
- ``joint_velocity``: a joint faster than ``VELOCITY_LIMIT * overspeed_factor``;
- ``observation_range``: an observation term outside its bound
  (:attr:`SafetyCfg.observation_bounds`);
- ``tilt``: the angle between the pelvis z axis and the world z axis over ``max_tilt_rad`` (from the
  IMU).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from meshmimic_envs.deploy.observation import RobotState
from meshmimic_envs.robots import g1

FAULT_KINDS = (
    "stale_state",
    "non_finite",
    "joint_limit",
    "joint_velocity",
    "observation_range",
    "tilt",
    "estop",
    "backend",
)


@dataclass(kw_only=True)
class SafetyCfg:
    """Limits of the safety layer (units per field)."""

    stale_timeout_s: float = 0.05
    """Age of the newest state beyond which the controller damps, s (25 LowState periods at 500 Hz).
    """
    joint_limit_margin: float = 0.1
    """How far a measured joint may be outside its range before damping, rad."""
    target_margin: float = 0.01
    """PD targets are kept this far inside the joint range, rad."""
    velocity_limit_factor: float = 1.0
    """Targets move at most ``factor * VELOCITY_LIMIT`` (rad/s)."""
    overspeed_factor: float = 1.2
    """A measured joint speed over ``factor * VELOCITY_LIMIT`` damps (unitless)."""
    torque_limit_factor: float = 1.0
    """PD torques are kept under ``factor * EFFORT_LIMIT`` (unitless)."""
    max_tilt_rad: float = 1.0
    """Pelvis tilt (angle of its z axis from vertical) beyond which the controller damps, rad."""
    observation_bounds: dict[str, float] = field(
        default_factory=lambda: {
            "ref_anchor_pos_b": 1.5,
            "base_lin_vel_b": 10.0,
            "base_ang_vel_b": 30.0,
            "joint_vel": 60.0,
            "joint_pos_rel": 2 * np.pi,
            "last_action": 100.0,
            "ref_joint_pos": 2 * np.pi,
            "ref_joint_vel": 60.0,
            "ref_anchor_ori_b": 1.0 + 1e-6,
        }
    )
    """Largest ``|value|`` of each observation term (m, m/s, rad/s, rad; unitless for actions/6D).
    """
    damping_kd_factor: float = 1.0
    """Damping mode commands ``kp = 0``, ``kd = factor * bundle kd`` (unitless)."""


@dataclass(frozen=True, kw_only=True)
class SafetyEvent:
    """One fault: when, what, and the detail (joint, value)."""

    time: float
    """Controller clock, s."""
    kind: str
    """One of :data:`FAULT_KINDS`."""
    detail: str

    def to_json(self) -> dict:
        return {"time": round(self.time, 4), "kind": self.kind, "detail": self.detail}


def tilt_angle(quat_wxyz: np.ndarray) -> float:
    """Angle (rad) between the body z axis and the world z axis: ``acos(1 - 2 (x^2 + y^2))``."""
    w, x, y, z = np.asarray(quat_wxyz, dtype=np.float64) / np.linalg.norm(quat_wxyz)
    return float(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)))


class SafetyMonitor:
    """Checks states and observations, and clamps commands, against :class:`SafetyCfg`."""

    def __init__(self, cfg: SafetyCfg | None = None):
        self.cfg = cfg or SafetyCfg()
        self.limits = g1.joint_limits()  # (29, 2) rad
        self.clamp_counts = {"position": 0, "velocity": 0, "torque": 0}

    def check_state(
        self, state: RobotState | None, now: float, *, need_torso: bool = False
    ) -> SafetyEvent | None:
        """The first fault of ``state`` at time ``now`` (s), or None.

        ``need_torso``: the policy reads the motion-capture torso position, so its absence or age is
        a fault.
        """
        cfg = self.cfg
        if state is None:
            return SafetyEvent(time=now, kind="stale_state", detail="no state received yet")
        age = now - state.stamp
        if age > cfg.stale_timeout_s:
            return SafetyEvent(
                time=now,
                kind="stale_state",
                detail=f"newest state is {age * 1e3:.1f} ms old (> {cfg.stale_timeout_s * 1e3:.0f} "
                "ms)",
            )
        if need_torso:
            if state.torso_pos_w is None:
                return SafetyEvent(
                    time=now, kind="stale_state", detail="no torso position (motion capture)"
                )
            t_age = now - (state.torso_stamp if state.torso_stamp is not None else state.stamp)
            if t_age > cfg.stale_timeout_s:
                return SafetyEvent(
                    time=now,
                    kind="stale_state",
                    detail=f"torso position is {t_age * 1e3:.1f} ms old",
                )
        for name in ("joint_pos", "joint_vel", "imu_quat", "imu_gyro", "torso_pos_w"):
            value = getattr(state, name)
            if value is not None and not np.all(np.isfinite(value)):
                return SafetyEvent(
                    time=now, kind="non_finite", detail=f"{name} has non-finite values"
                )
        q, lim, m = state.joint_pos, self.limits, cfg.joint_limit_margin
        out = (q < lim[:, 0] - m) | (q > lim[:, 1] + m)
        if np.any(out):
            j = int(np.argmax(out))
            return SafetyEvent(
                time=now,
                kind="joint_limit",
                detail=f"{g1.JOINT_NAMES[j]} at {q[j]:.3f} rad, range [{lim[j, 0]:.3f}, "
                f"{lim[j, 1]:.3f}] +- {m}",
            )
        fast = np.abs(state.joint_vel) > cfg.overspeed_factor * g1.VELOCITY_LIMIT
        if np.any(fast):
            j = int(np.argmax(fast))
            return SafetyEvent(
                time=now,
                kind="joint_velocity",
                detail=f"{g1.JOINT_NAMES[j]} at {state.joint_vel[j]:.1f} rad/s",
            )
        tilt = tilt_angle(state.imu_quat)
        if tilt > cfg.max_tilt_rad:
            return SafetyEvent(
                time=now, kind="tilt", detail=f"pelvis tilt {tilt:.2f} rad > {cfg.max_tilt_rad}"
            )
        return None

    def check_observation(
        self, obs: np.ndarray, layout: dict[str, slice], now: float
    ) -> SafetyEvent | None:
        """The first non-finite or out-of-bound term of a policy observation, or None."""
        if not np.all(np.isfinite(obs)):
            bad = [k for k, sl in layout.items() if not np.all(np.isfinite(obs[sl]))]
            return SafetyEvent(
                time=now, kind="non_finite", detail=f"observation terms {bad} are not finite"
            )
        for name, sl in layout.items():
            bound = self.cfg.observation_bounds.get(name)
            if bound is not None:
                peak = float(np.max(np.abs(obs[sl])))
                if peak > bound:
                    return SafetyEvent(
                        time=now,
                        kind="observation_range",
                        detail=f"{name} reaches {peak:.3f} > {bound}",
                    )
        return None

    def clamp_target(
        self,
        target: np.ndarray,
        prev_target: np.ndarray | None,
        state: RobotState,
        kp: np.ndarray,
        kd: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Clamp a PD target (29,) rad: joint range, rate, and torque (see the module docstring)."""
        cfg = self.cfg
        out = np.clip(
            target, self.limits[:, 0] + cfg.target_margin, self.limits[:, 1] - cfg.target_margin
        )
        self.clamp_counts["position"] += int(np.any(out != target))
        if prev_target is not None:
            step = cfg.velocity_limit_factor * g1.VELOCITY_LIMIT * dt
            clamped = np.clip(out, prev_target - step, prev_target + step)
            self.clamp_counts["velocity"] += int(np.any(clamped != out))
            out = clamped
        tau_max = cfg.torque_limit_factor * g1.EFFORT_LIMIT
        with np.errstate(divide="ignore", invalid="ignore"):
            lo = np.where(kp > 0, state.joint_pos + (kd * state.joint_vel - tau_max) / kp, -np.inf)
            hi = np.where(kp > 0, state.joint_pos + (kd * state.joint_vel + tau_max) / kp, np.inf)
        clamped = np.clip(out, lo, hi)
        self.clamp_counts["torque"] += int(np.any(clamped != out))
        return clamped
