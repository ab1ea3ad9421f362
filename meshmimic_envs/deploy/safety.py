"""The safety layer: command clamps, and the checks that send the controller to damping mode.

Clamps (applied to every command, counted, never fatal):

- position: the PD target stays inside the joint range shrunk by ``target_margin`` rad;
- velocity: the target moves at most ``VELOCITY_LIMIT * velocity_limit_factor * dt`` per command;
- torque: the target is moved so that ``|kp (q* - q) - kd dq| <= EFFORT_LIMIT *
  torque_limit_factor``, i.e. ``q*`` is clamped to ``q + (kd dq +- tau_max) / kp``.

Faults (any one switches to damping within the command tick it is seen in), checked in this order
on every state as it reaches the controller:

- ``stale_state``: no state, a state older than ``stale_timeout_s`` by its receive stamp, or a state
  whose own ``tick`` has not advanced for ``stale_timeout_s`` while it keeps arriving (a frozen
  state re-published with fresh stamps);
- ``future_stamp``: a receive stamp ahead of the controller's clock by more than
  ``future_stamp_s`` (a backend stamping with another clock, a corrupted stamp);
- ``bad_state``: a field of the wrong shape (28 joint values, a ``(1, 29)`` array: nothing is
  broadcast) or dtype (object, complex, bool, strings), or a stamp/tick that is not a number;
- ``tick_backwards``: the state's ``tick`` is behind the previous one (a replayed or reordered
  message; uint32 wrap-around allowed);
- ``tick_future``: the ``tick`` claims a time later than its arrival allows (``tick * tick_s`` ahead
  of the receive clock by more than ``tick_future_s`` beyond the least-delayed message);
- ``non_finite``: a NaN or inf in the state, the observation or the action;
- ``bad_quaternion``: the IMU quaternion's norm is off 1 by more than ``quat_norm_tolerance`` (a
  zero, 1e-300 or unnormalised quaternion would make the tilt NaN, and ``NaN > max_tilt`` is
  False);
- ``joint_limit``: a joint outside its range by more than ``joint_limit_margin`` rad;
- ``joint_velocity``: a joint faster than ``VELOCITY_LIMIT * overspeed_factor``;
- ``torque``: a measured joint torque over ``EFFORT_LIMIT * max_torque_factor`` (a motor or sensor
  fault: the commanded torque is clamped to the limit);
- ``tilt``: the angle between the pelvis z axis and the world z axis over ``max_tilt_rad`` (from the
  IMU);
- ``stuck_encoder`` (:meth:`SafetyMonitor.check_encoders`): a joint's reading unchanged for
  ``stuck_encoder_s`` of fresh states while its command moved by more than ``stuck_encoder_rad``;
- ``observation_range``: an observation term outside its bound
  (:attr:`SafetyCfg.observation_bounds`).

The controller adds ``policy`` (the policy raised), ``backend`` (the backend raised),
``exception`` (anything else raised in a tick), ``watchdog`` (the loop itself stalled) and
``estop``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from meshmimic_envs.deploy.observation import RobotState
from meshmimic_envs.robots import g1

FAULT_KINDS = (
    "stale_state",
    "future_stamp",
    "bad_state",
    "tick_backwards",
    "tick_future",
    "non_finite",
    "bad_quaternion",
    "joint_limit",
    "joint_velocity",
    "torque",
    "tilt",
    "stuck_encoder",
    "observation_range",
    "policy",
    "backend",
    "exception",
    "watchdog",
    "estop",
)

TICK_S = 0.001
"""Time per ``LowState.tick`` on the G1, s (a millisecond counter; unitree_mujoco's bridge
publishes ``round(time / 1e-3)``, and so does this project's simulator)."""

NUM_JOINTS = len(g1.JOINT_NAMES)
STATE_SHAPES: dict[str, tuple[int, ...]] = {
    "joint_pos": (NUM_JOINTS,),
    "joint_vel": (NUM_JOINTS,),
    "imu_quat": (4,),
    "imu_gyro": (3,),
    "joint_torque": (NUM_JOINTS,),
    "torso_pos_w": (3,),
    "base_lin_vel_b": (3,),
}
"""The shape of each array field of :class:`RobotState` (the last three may be None)."""
OPTIONAL_FIELDS = ("joint_torque", "torso_pos_w", "base_lin_vel_b")


@dataclass(kw_only=True)
class SafetyCfg:
    """Limits of the safety layer (units per field)."""

    stale_timeout_s: float = 0.05
    """Age of the newest state beyond which the controller damps, s (25 LowState periods at 500 Hz);
    also the longest a state's ``tick`` may stay frozen while states keep arriving."""
    future_stamp_s: float = 0.001
    """How far a state's receive stamp may be ahead of the controller's clock, s (none should:
    the backend stamps on arrival with that clock)."""
    tick_s: float = TICK_S
    """Time per ``RobotState.tick``, s (the G1's LowState: 1 ms)."""
    tick_future_s: float = 0.2
    """How far a state's ``tick * tick_s`` may run ahead of its arrival, beyond the offset of the
    least-delayed state so far, s (a real-time simulator catching up after a lag gains up to 50
    ms; a replayed or corrupted tick is off by far more)."""
    quat_norm_tolerance: float = 0.01
    """Largest ``| |q| - 1 |`` of the IMU quaternion (unitless)."""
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
    max_torque_factor: float = 1.5
    """A measured joint torque over ``factor * EFFORT_LIMIT`` damps (unitless; the motors clamp
    theirs at the limit, so more is a fault)."""
    max_tilt_rad: float = 1.0
    """Pelvis tilt (angle of its z axis from vertical) beyond which the controller damps, rad."""
    stuck_encoder_s: float = 0.05
    """An encoder reading that stays unchanged this long (by the state's tick) while its command
    moves by ``stuck_encoder_rad`` is stuck, s."""
    stuck_encoder_rad: float = 0.02
    """Commanded motion that a working joint cannot ignore for ``stuck_encoder_s``, rad."""
    stuck_encoder_tol_rad: float = 1e-6
    """A reading that changes by less than this counts as unchanged, rad (the G1's encoders and the
    float32 LowState resolve far finer motion)."""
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
    """Angle (rad) between the body z axis and the world z axis: ``acos(1 - 2 (x^2 + y^2))`` of
    the normalised quaternion; ``pi`` (the worst tilt) for a zero, subnormal or non-finite one, so
    that a broken IMU never reads as upright."""
    q = np.asarray(quat_wxyz, dtype=np.float64).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        return float(np.pi)
    scale = np.max(np.abs(q))
    if not scale > 1e-150:  # 1e-300 would underflow in the norm
        return float(np.pi)
    q = q / scale
    w, x, y, z = q / np.linalg.norm(q)
    return float(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)))


def state_shape_error(state) -> str | None:
    """Why ``state`` is not a well-formed :class:`RobotState` (shapes, dtypes, stamp, tick), or
    None. Nothing is broadcast: a ``(1, 29)`` or 28-value joint array is an error."""
    if not isinstance(state, RobotState):
        return f"state is a {type(state).__name__}, not a RobotState"
    for name, shape in STATE_SHAPES.items():
        value = getattr(state, name)
        if value is None:
            if name in OPTIONAL_FIELDS:
                continue
            return f"{name} is missing"
        if not isinstance(value, np.ndarray):
            return f"{name} is a {type(value).__name__}, not a numpy array"
        if value.dtype.kind not in "fiu":
            return f"{name} has dtype {value.dtype} (needs a real number dtype)"
        if value.shape != shape:
            return f"{name} has shape {value.shape}, expected {shape}"
    for name in ("stamp", "torso_stamp"):
        value = getattr(state, name)
        if value is None and name == "torso_stamp":
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            return f"{name} is {value!r}, not a number"
        if not np.isfinite(value):
            return f"{name} is {value}"
    if isinstance(state.tick, bool) or not isinstance(state.tick, (int, np.integer)):
        return f"tick is {state.tick!r}, not an integer"
    return None


class SafetyMonitor:
    """Checks states and observations, and clamps commands, against :class:`SafetyCfg`.

    It keeps what the freshness and stuck-encoder checks need from one state to the next;
    :meth:`reset` forgets it (a new run).
    """

    def __init__(self, cfg: SafetyCfg | None = None):
        self.cfg = cfg or SafetyCfg()
        self.limits = g1.joint_limits()  # (29, 2) rad
        self.clamp_counts = {"position": 0, "velocity": 0, "torque": 0}
        self.repeated_ticks = 0
        """States that arrived with the tick of the previous one (counted; frozen is a fault)."""
        self.reset()

    def reset(self) -> None:
        """Forget the previous state (tick, arrival, encoder readings)."""
        self._tick: int | None = None
        self._tick_stamp: float | None = None  # arrival of the newest state
        self._tick_since: float | None = None  # first arrival of the newest tick
        self._min_lead: float | None = None  # least tick-minus-arrival offset seen, s
        self._enc: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def _check_tick(self, state: RobotState, now: float) -> SafetyEvent | None:
        cfg = self.cfg
        tick, stamp = int(state.tick), float(state.stamp)
        if self._tick is None:
            self._tick, self._tick_stamp, self._tick_since = tick, stamp, stamp
        elif stamp != self._tick_stamp:  # a new arrival
            step = (tick - self._tick) & 0xFFFFFFFF
            if step >= 0x80000000:
                return SafetyEvent(
                    time=now,
                    kind="tick_backwards",
                    detail=f"state tick {tick} after tick {self._tick}",
                )
            if step == 0:
                self.repeated_ticks += 1
            else:
                self._tick, self._tick_since = tick, stamp
            self._tick_stamp = stamp
        frozen = now - self._tick_since
        if frozen > cfg.stale_timeout_s:
            return SafetyEvent(
                time=now,
                kind="stale_state",
                detail=f"state tick frozen at {tick} for {frozen * 1e3:.1f} ms (> "
                f"{cfg.stale_timeout_s * 1e3:.0f} ms)",
            )
        lead = tick * cfg.tick_s - stamp
        if self._min_lead is None or lead < self._min_lead:
            self._min_lead = lead
        ahead = lead - self._min_lead
        if ahead > cfg.tick_future_s:
            return SafetyEvent(
                time=now,
                kind="tick_future",
                detail=f"state tick {tick} is {ahead * 1e3:.1f} ms ahead of its arrival (> "
                f"{cfg.tick_future_s * 1e3:.0f} ms)",
            )
        return None

    def check_state(
        self, state: RobotState | None, now: float, *, need_torso: bool = False
    ) -> SafetyEvent | None:
        """The first fault of ``state`` at time ``now`` (s), or None (see the module docstring for
        the order).

        ``need_torso``: the policy reads the motion-capture torso position, so its absence or age is
        a fault.
        """
        cfg = self.cfg
        if state is None:
            return SafetyEvent(time=now, kind="stale_state", detail="no state received yet")
        why = state_shape_error(state)
        if why is not None:
            return SafetyEvent(time=now, kind="bad_state", detail=why)
        age = now - state.stamp
        if age < -cfg.future_stamp_s:
            return SafetyEvent(
                time=now,
                kind="future_stamp",
                detail=f"state stamp is {-age * 1e3:.1f} ms ahead of the controller's clock",
            )
        if age > cfg.stale_timeout_s:
            return SafetyEvent(
                time=now,
                kind="stale_state",
                detail=f"newest state is {age * 1e3:.1f} ms old (> {cfg.stale_timeout_s * 1e3:.0f} "
                "ms)",
            )
        event = self._check_tick(state, now)
        if event is not None:
            return event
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
        for name in STATE_SHAPES:
            value = getattr(state, name)
            if value is not None and not np.all(np.isfinite(value)):
                return SafetyEvent(
                    time=now, kind="non_finite", detail=f"{name} has non-finite values"
                )
        norm = float(np.sqrt(np.sum(np.square(state.imu_quat.astype(np.float64)))))
        if not abs(norm - 1.0) <= cfg.quat_norm_tolerance:
            return SafetyEvent(
                time=now,
                kind="bad_quaternion",
                detail=f"imu_quat has norm {norm:.3g} (needs 1 +- {cfg.quat_norm_tolerance})",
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
        if state.joint_torque is not None:
            strong = np.abs(state.joint_torque) > cfg.max_torque_factor * g1.EFFORT_LIMIT
            if np.any(strong):
                j = int(np.argmax(strong))
                return SafetyEvent(
                    time=now,
                    kind="torque",
                    detail=f"{g1.JOINT_NAMES[j]} measures {state.joint_torque[j]:.1f} N m (limit "
                    f"{g1.EFFORT_LIMIT[j]:.0f} x {cfg.max_torque_factor})",
                )
        tilt = tilt_angle(state.imu_quat)
        if not tilt <= cfg.max_tilt_rad:
            return SafetyEvent(
                time=now, kind="tilt", detail=f"pelvis tilt {tilt:.2f} rad > {cfg.max_tilt_rad}"
            )
        return None

    def check_encoders(
        self, state: RobotState, command_q: np.ndarray | None, now: float
    ) -> SafetyEvent | None:
        """``stuck_encoder`` if a joint's reading has not changed for ``stuck_encoder_s`` (by the
        state's tick) while the command sent to it (``command_q`` (29,) rad, the last PD target)
        moved by more than ``stuck_encoder_rad``; else None. Call once per tick with a state that
        passed :meth:`check_state`."""
        cfg = self.cfg
        q, t = state.joint_pos.astype(np.float64), int(state.tick) * cfg.tick_s
        if self._enc is None:
            self._enc = (
                q.copy(),
                np.full(NUM_JOINTS, t),
                np.full(NUM_JOINTS, np.nan),
                np.zeros(NUM_JOINTS),
            )
        if command_q is None:
            return None
        cmd = np.asarray(command_q, dtype=np.float64)
        ref_q, since, ref_cmd, moved = self._enc
        changed = np.abs(q - ref_q) > cfg.stuck_encoder_tol_rad
        ref_q[changed], since[changed] = q[changed], t
        ref_cmd[changed | np.isnan(ref_cmd)] = cmd[changed | np.isnan(ref_cmd)]
        moved[changed] = 0.0
        moved[:] = np.maximum(moved, np.abs(cmd - ref_cmd))
        stuck = (t - since >= cfg.stuck_encoder_s) & (moved > cfg.stuck_encoder_rad)
        if np.any(stuck):
            j = int(np.argmax(stuck))
            n = int(np.sum(stuck))
            return SafetyEvent(
                time=now,
                kind="stuck_encoder",
                detail=f"{g1.JOINT_NAMES[j]}{f' (and {n - 1} more)' if n > 1 else ''} reads "
                f"{q[j]:.4f} rad unchanged for {(t - since[j]) * 1e3:.0f} ms while commanded "
                f"{moved[j]:.3f} rad of motion",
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
