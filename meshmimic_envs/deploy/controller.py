"""``G1Controller``: the 50 Hz policy loop with 500 Hz motor commands, a safety layer and explicit
states.

States and transitions (each logged on ``meshmimic.deploy`` and kept in
:attr:`G1Controller.transitions`)::

    idle --start()--> stand_up --(stand_up_s elapsed)--> run
    stand_up | run --(fault: stale state, NaN, limits, tilt, bad observation)--> damping
    any --estop()--> estop            damping | estop --reset()--> idle

- ``idle``: no commands are sent (the motors keep whatever mode they are in).
- ``stand_up``: PD targets move linearly from the measured pose to the reference's start frame
  (``ControllerCfg.start_frame``, default the first) over
  ``stand_up_s``, with the bundle's gains times ``stand_up_kp_scale`` / ``stand_up_kd_scale``
  (``run`` uses the bundle's gains).
- ``run``: every ``500 / control_hz`` command ticks the observation is built, the ONNX policy runs
  and the PD target becomes ``q0 + action_scale * clip(action)``; between policy steps the same
  target is re-sent, so the motors get a command every 2 ms. The reference frame starts at
  ``start_frame`` and advances by one per policy step (held at the end, or looped back one gait
  cycle at ``loop``'s end frame).
- ``damping`` / ``estop``: ``kp = 0``, ``kd = damping_kd_factor * kd`` (``tau = -kd dq``); latched
  until :meth:`reset`.

The safety checks run on every command tick (2 ms), so a fault found in the state moves the
controller to damping at that tick, well within one control period (20 ms).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from meshmimic_envs.deploy.backends.mujoco_sim import MotorCommand
from meshmimic_envs.deploy.bundle import COMMAND_HZ, PolicyBundle
from meshmimic_envs.deploy.observation import ObservationBuilder, RobotState
from meshmimic_envs.deploy.safety import SafetyCfg, SafetyEvent, SafetyMonitor, tilt_angle
from meshmimic_envs.errors import InvalidBundle, InvalidConfig, MeshMimicError

log = logging.getLogger("meshmimic.deploy")


class Mode(StrEnum):
    """The controller's states."""

    IDLE = "idle"
    STAND_UP = "stand_up"
    RUN = "run"
    DAMPING = "damping"
    ESTOP = "estop"


@dataclass(kw_only=True)
class ControllerCfg:
    """The controller's timing and limits (units per field)."""

    stand_up_s: float = 2.0
    """Duration of the ramp to the reference's first frame, s (0: straight to run)."""
    stand_up_kp_scale: float = 8.0
    """Stand-up stiffness relative to the bundle's kp (unitless). The BeyondMimic gains are made
    for a policy that compensates gravity and balances: in sim2sim a PD hold of the stance with
    them tips over after 1.4 s (x 4: 1.8 s; x 8 holds), so the ramp, which has no policy yet,
    holds the robot stiffer."""
    stand_up_kd_scale: float = 2.0
    """Stand-up damping relative to the bundle's kd (unitless)."""
    auto_run: bool = True
    """Enter ``run`` when the stand-up ramp ends (else stay in ``stand_up`` until
    :meth:`G1Controller.run_policy`)."""
    fall_tilt_rad: float = 0.8
    """Pelvis tilt counted as a fall in the summary, rad."""
    fall_height: float = 0.4
    """Torso height (motion capture) below which a fall is counted, m."""
    command_hz: float = COMMAND_HZ
    """Rate of motor commands and safety checks, Hz (the G1: 500; a multiple of the policy rate).
    """
    align_yaw: bool = True
    """On entering ``run``, turn the IMU's heading onto the reference torso's heading at
    ``start_frame`` (the robot is placed where the clip starts; a real IMU's yaw is arbitrary)."""
    start_frame: int = 0
    """Reference frame (at the policy rate) that ``stand_up`` goes to and ``run`` starts from;
    frames before it are skipped (a clip's lead-in, or a start inside a gait cycle)."""
    loop: tuple[int, int] | None = None
    """``(end, period)``, frames: a reference made of repeated gait cycles goes on at ``end -
    period`` each time it reaches ``end``, its torso position shifted by one cycle's displacement,
    so it never ends (None: the last frame is held)."""
    max_late_s: float = 0.1
    """A loop that falls this far behind its schedule skips ahead instead of catching up, s."""
    safety: SafetyCfg = field(default_factory=SafetyCfg)
    """The safety layer."""


@dataclass(frozen=True, kw_only=True)
class Transition:
    """One state change."""

    time: float
    """Controller clock, s."""
    source: Mode
    target: Mode
    reason: str

    def to_json(self) -> dict:
        return {
            "time": round(self.time, 4),
            "from": self.source.value,
            "to": self.target.value,
            "reason": self.reason,
        }


class G1Controller:
    """Runs a policy bundle on a backend (sim2sim or the real G1).

    A backend provides ``now() -> s``, ``latest_state() -> RobotState | None``,
    ``send(MotorCommand)``, ``sleep_until(t)`` and ``close()``.

    Args:
        bundle: a loaded :class:`~meshmimic_envs.deploy.bundle.PolicyBundle`.
        backend: the robot (see above).
        clip: the reference clip; default the bundle's ``clip.npz``, else the scene named by
        ``clip_id``.
        cfg: timing and safety limits.
    """

    def __init__(
        self, bundle: PolicyBundle, backend, *, clip=None, cfg: ControllerCfg | None = None
    ):
        self.bundle, self.backend = bundle, backend
        self.cfg = cfg = cfg or ControllerCfg()
        meta = bundle.metadata
        if clip is None:
            clip = bundle.clip
        if clip is None:
            if not meta.clip_id:
                raise InvalidBundle(
                    f"{bundle.folder}: no clip.npz and no clip_id; pass the clip explicitly"
                )
            from meshmimic_envs.scenes import load_scene

            clip = load_scene(meta.clip_id).clip
        self.builder = ObservationBuilder(meta, clip)
        self.safety = SafetyMonitor(cfg.safety)
        self.kp, self.kd = meta.array("kp"), meta.array("kd")
        self.stand_up_kp = cfg.stand_up_kp_scale * self.kp
        self.stand_up_kd = cfg.stand_up_kd_scale * self.kd
        self.default_joint_pos, self.action_scale = (
            meta.array("default_joint_pos"),
            meta.array("action_scale"),
        )
        ratio = cfg.command_hz / meta.control_hz
        if cfg.command_hz <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise InvalidConfig(
                f"ControllerCfg.command_hz {cfg.command_hz} must be a multiple of the policy's "
                f"{meta.control_hz} Hz"
            )
        self.decimation = int(round(ratio))
        if cfg.loop is not None:
            end, period = (int(x) for x in cfg.loop)
            if not 0 < period <= end < self.builder.num_frames:
                raise InvalidConfig(
                    f"ControllerCfg.loop (end {end}, period {period}) needs 0 < period <= end < "
                    f"{self.builder.num_frames} (the clip's frames at {meta.control_hz} Hz)"
                )
        if not 0 <= cfg.start_frame < self.builder.num_frames:
            raise InvalidConfig(
                f"ControllerCfg.start_frame {cfg.start_frame} is outside the clip's frames [0, "
                f"{self.builder.num_frames - 1}] at {meta.control_hz} Hz"
            )
        self.command_dt = 1.0 / cfg.command_hz
        self.mode = Mode.IDLE
        self.transitions: list[Transition] = []
        self.events: list[SafetyEvent] = []
        self.last_action = np.zeros(len(self.kp))
        self.target: np.ndarray | None = None
        self.prev_command: np.ndarray | None = None
        self.frame = 0
        self.loops = 0
        """Times a looped reference went back one period."""
        self.ticks = 0
        self.policy_steps = 0
        self.late_ticks = 0
        self.max_lateness_s = 0.0
        """Largest delay of a tick after its scheduled time, s."""
        self.max_tick_gap_s = 0.0
        """Largest time between two consecutive ticks, s (a fault is caught within one gap)."""
        self._last_tick_at: float | None = None
        self.falls = 0
        self._fallen = False
        self._run_start: float | None = None
        self.time_up_s = 0.0
        self._stand: tuple[float, np.ndarray, np.ndarray] | None = None
        self._run_tick0 = 0
        self.policy_time_s: list[float] = []

    # ------------------------------------------------------------ states
    def _enter(self, mode: Mode, reason: str) -> None:
        if mode == self.mode:
            return
        now = self.backend.now()
        if self.mode == Mode.RUN and self._run_start is not None:
            self.time_up_s += now - self._run_start
            self._run_start = None
        t = Transition(time=now, source=self.mode, target=mode, reason=reason)
        self.transitions.append(t)
        log.info("state %s -> %s at %.3f s (%s)", t.source.value, t.target.value, now, reason)
        self.mode = mode
        if mode == Mode.RUN:
            self._run_start = now
            self._run_tick0 = self.ticks
            self.frame = self.cfg.start_frame
            self.builder.reset()
            state = self.backend.latest_state()
            if self.cfg.align_yaw and state is not None and np.all(np.isfinite(state.imu_quat)):
                dyaw = self.builder.align_yaw(state, self.cfg.start_frame)
                log.info("heading aligned to the reference: yaw offset %.3f rad", dyaw)
            self.last_action[:] = 0.0

    def start(self) -> None:
        """``idle -> stand_up`` (or straight to ``run`` with ``stand_up_s = 0``)."""
        if self.mode != Mode.IDLE:
            raise MeshMimicError(
                f"start() needs the idle state, the controller is in {self.mode.value}"
            )
        self._stand = None
        self._enter(Mode.STAND_UP, "start")

    def run_policy(self) -> None:
        """``stand_up -> run`` by hand (with ``auto_run=False``)."""
        if self.mode == Mode.STAND_UP:
            self._enter(Mode.RUN, "operator")

    def estop(self, reason: str = "operator") -> None:
        """Emergency stop: damping, latched until :meth:`reset`."""
        self.events.append(SafetyEvent(time=self.backend.now(), kind="estop", detail=reason))
        self._enter(Mode.ESTOP, f"e-stop: {reason}")
        self._send_damping(self.backend.latest_state())

    def reset(self) -> None:
        """``damping | estop -> idle`` (the operator has made the robot safe)."""
        if self.mode in (Mode.DAMPING, Mode.ESTOP):
            self._enter(Mode.IDLE, "reset")
            self.target = self.prev_command = None

    def _fault(self, event: SafetyEvent) -> None:
        self.events.append(event)
        log.warning("safety: %s: %s", event.kind, event.detail)
        self._enter(Mode.DAMPING, f"{event.kind}: {event.detail}")

    # ------------------------------------------------------------ commands
    def _send_damping(self, state: RobotState | None) -> None:
        q = (
            state.joint_pos
            if state is not None and np.all(np.isfinite(state.joint_pos))
            else self.default_joint_pos
        )
        self.backend.send(MotorCommand.damping(q, self.cfg.safety.damping_kd_factor * self.kd))

    def _send_target(self, state: RobotState) -> None:
        if self.mode == Mode.STAND_UP:
            kp, kd = self.stand_up_kp, self.stand_up_kd
        else:
            kp, kd = self.kp, self.kd
        q_cmd = self.safety.clamp_target(
            self.target, self.prev_command, state, kp, kd, self.command_dt
        )
        self.prev_command = q_cmd
        z = np.zeros_like(q_cmd)
        self.backend.send(MotorCommand(q=q_cmd, dq=z, kp=kp, kd=kd, tau=z))

    def _policy_step(self, state: RobotState, now: float) -> bool:
        """One policy step; False if it faulted."""
        t0 = time.perf_counter()
        obs = self.builder.build(state, self.frame, self.last_action)
        event = self.safety.check_observation(obs, self.builder.layout, now)
        if event is not None:
            self._fault(event)
            return False
        action = self.bundle.act(obs)
        if not np.all(np.isfinite(action)):
            self._fault(
                SafetyEvent(time=now, kind="non_finite", detail="policy action is not finite")
            )
            return False
        limit = self.bundle.metadata.action_limit
        if limit is not None:
            action = np.clip(action, -limit, limit)
        self.last_action = action
        self.target = self.default_joint_pos + self.action_scale * action
        self.frame = min(self.frame + 1, self.builder.num_frames - 1)
        loop = self.cfg.loop
        if loop is not None and self.frame >= loop[0]:
            self.frame = self.builder.loop_back(self.frame, loop[1])
            self.loops += 1
        self.policy_steps += 1
        self.policy_time_s.append(time.perf_counter() - t0)
        return True

    def _count_falls(self, state: RobotState) -> None:
        fallen = tilt_angle(state.imu_quat) > self.cfg.fall_tilt_rad or (
            state.torso_pos_w is not None and state.torso_pos_w[2] < self.cfg.fall_height
        )
        if fallen and not self._fallen:
            self.falls += 1
            log.warning("fall detected at %.3f s", self.backend.now())
        self._fallen = fallen

    def tick(self) -> Mode:
        """One command tick: read and check the state, step the policy when due, send a command."""
        now = self.backend.now()
        state = self.backend.latest_state()
        self.ticks += 1
        if self._last_tick_at is not None:
            self.max_tick_gap_s = max(self.max_tick_gap_s, now - self._last_tick_at)
        self._last_tick_at = now
        if (
            state is not None
            and np.all(np.isfinite(state.imu_quat))
            and np.all(np.isfinite(state.torso_pos_w if state.torso_pos_w is not None else 0.0))
        ):
            self._count_falls(state)
        if self.mode in (Mode.DAMPING, Mode.ESTOP):
            self._send_damping(state)
            return self.mode
        if self.mode == Mode.IDLE:
            return self.mode
        event = self.safety.check_state(
            state, now, need_torso=self.bundle.metadata.state_estimation
        )
        if event is not None:
            self._fault(event)
            self._send_damping(state)
            return self.mode
        if self.mode == Mode.STAND_UP:
            if self._stand is None:
                goal = self.builder.joint_pos_ref[self.cfg.start_frame].copy()
                self._stand = (now, state.joint_pos.copy(), goal)
                self.prev_command = state.joint_pos.copy()
            t0, q_start, q_goal = self._stand
            s = 1.0 if self.cfg.stand_up_s <= 0 else min(1.0, (now - t0) / self.cfg.stand_up_s)
            self.target = q_start + s * (q_goal - q_start)
            if s >= 1.0 and self.cfg.auto_run:
                self._enter(Mode.RUN, "stand-up done")
        if self.mode == Mode.RUN and (self.ticks - 1 - self._run_tick0) % self.decimation == 0:
            if not self._policy_step(state, now):
                self._send_damping(state)
                return self.mode
        self._send_target(state)
        return self.mode

    # ------------------------------------------------------------ loop
    def run(self, duration_s: float, *, start: bool = True) -> dict:
        """Tick at 500 Hz for ``duration_s`` (s, backend clock) and return :meth:`summary`."""
        if start and self.mode == Mode.IDLE:
            self.start()
        t_begin = self.backend.now()
        t_next = t_begin
        while True:
            now = self.backend.now()
            if now - t_begin >= duration_s:
                break
            self.max_lateness_s = max(self.max_lateness_s, now - t_next)
            self.tick()
            t_next += self.command_dt
            now = self.backend.now()
            if now - t_next > self.cfg.max_late_s:
                self.late_ticks += 1
                self.max_lateness_s = max(self.max_lateness_s, now - t_next)
                t_next = now
            self.backend.sleep_until(t_next)
        self.wall_duration_s = self.backend.now() - t_begin
        return self.summary()

    def summary(self) -> dict:
        """Time up (s in ``run``), falls, safety events, transitions, clamps and timing, JSON-ready
        data."""
        time_up = self.time_up_s + (
            self.backend.now() - self._run_start if self._run_start is not None else 0.0
        )
        pt = np.array(self.policy_time_s) * 1e3 if self.policy_time_s else np.zeros(1)
        return {
            "backend": getattr(self.backend, "name", type(self.backend).__name__),
            "bundle": str(self.bundle.folder),
            "final_state": self.mode.value,
            "time_up_s": round(float(time_up), 4),
            "falls": self.falls,
            "safety_events": [e.to_json() for e in self.events],
            "transitions": [t.to_json() for t in self.transitions],
            "ticks": self.ticks,
            "policy_steps": self.policy_steps,
            "reference_frame": self.frame,
            "reference_frames": self.builder.num_frames,
            "reference_loops": self.loops,
            "late_ticks": self.late_ticks,
            "max_tick_lateness_ms": round(self.max_lateness_s * 1e3, 3),
            "max_tick_gap_ms": round(self.max_tick_gap_s * 1e3, 3),
            "clamps": dict(self.safety.clamp_counts),
            "policy_ms": {
                "median": round(float(np.median(pt)), 4),
                "p99": round(float(np.percentile(pt, 99)), 4),
            },
        }
