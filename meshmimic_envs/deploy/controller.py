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
controller to damping at that tick, well within one control period (20 ms). Every failure ends in
damping: an exception in the policy or the observation is a ``policy``/``exception`` fault
(damping sent in the same tick, the loop goes on damping and the summary reports it); an
exception in the backend sends damping (best effort) and is re-raised; an interrupt e-stops and
is re-raised. A watchdog thread (``ControllerCfg.watchdog_s``) sends damping when the loop itself
stalls.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from meshmimic_envs.deploy.backends.mujoco_sim import MotorCommand
from meshmimic_envs.deploy.bundle import PolicyBundle
from meshmimic_envs.deploy.controller_cfg import ControllerCfg, Mode, Transition
from meshmimic_envs.deploy.observation import ObservationBuilder, RobotState
from meshmimic_envs.deploy.safety import SafetyEvent, SafetyMonitor, tilt_angle
from meshmimic_envs.errors import InvalidBundle, InvalidConfig, MeshMimicError
from meshmimic_envs.scenes import load_scene

__all__ = [
    "ControllerCfg",
    "G1Controller",
    "Mode",
    "Transition",
]

log = logging.getLogger("meshmimic.deploy")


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
        self._send_lock = threading.Lock()
        self._last_q: np.ndarray | None = None
        """Joint positions of the newest state that passed the checks (the damping command's q)."""
        self._now = 0.0
        """The backend clock at the newest tick (for events when the backend itself fails)."""
        self._alive = time.monotonic()
        """Wall time at which the newest tick started (the watchdog's heartbeat)."""
        self._watchdog_event: SafetyEvent | None = None
        self._damped_exc: BaseException | None = None
        self.watchdog_trips = 0
        self.watchdog_commands = 0
        """Damping commands sent by the watchdog thread."""

    # ------------------------------------------------------------ states
    def _clock(self) -> float:
        try:
            self._now = float(self.backend.now())
        except Exception:  # a failing backend: events keep the last good time
            pass
        return self._now

    def _enter(self, mode: Mode, reason: str, state: RobotState | None = None) -> None:
        if mode == self.mode:
            return
        now = self._clock()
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
            if state is None:
                state = self.backend.latest_state()
                if self.safety.check_state(state, now) is not None:
                    state = None
            if self.cfg.align_yaw and state is not None:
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
        self.prev_command = None
        self.safety.reset()
        self._watchdog_event = None
        self._enter(Mode.STAND_UP, "start")

    def run_policy(self) -> None:
        """``stand_up -> run`` by hand (with ``auto_run=False``)."""
        if self.mode == Mode.STAND_UP:
            self._enter(Mode.RUN, "operator")

    def estop(self, reason: str = "operator") -> None:
        """Emergency stop: damping, latched until :meth:`reset`."""
        self.events.append(SafetyEvent(time=self._clock(), kind="estop", detail=reason))
        self._enter(Mode.ESTOP, f"e-stop: {reason}")
        self._send_damping()

    def reset(self) -> None:
        """``damping | estop -> idle`` (the operator has made the robot safe)."""
        if self.mode in (Mode.DAMPING, Mode.ESTOP):
            self._enter(Mode.IDLE, "reset")
            self.target = self.prev_command = None

    def _fault(self, event: SafetyEvent) -> None:
        self.events.append(event)
        log.warning("safety: %s: %s", event.kind, event.detail)
        if self.mode != Mode.ESTOP:
            self._enter(Mode.DAMPING, f"{event.kind}: {event.detail}")

    # ------------------------------------------------------------ commands
    def _damping_command(self) -> MotorCommand:
        q = self._last_q if self._last_q is not None else self.default_joint_pos
        return MotorCommand.damping(q, self.cfg.safety.damping_kd_factor * self.kd)

    def _send_damping(self) -> None:
        """Damping (``kp = 0``; the command's ``q`` is the newest checked reading)."""
        with self._send_lock:
            self.backend.send(self._damping_command())

    def _send_target(self, state: RobotState) -> None:
        if self.mode == Mode.STAND_UP:
            kp, kd = self.stand_up_kp, self.stand_up_kd
        else:
            kp, kd = self.kp, self.kd
        q_cmd = self.safety.clamp_target(
            self.target, self.prev_command, state, kp, kd, self.command_dt
        )
        z = np.zeros_like(q_cmd)
        with self._send_lock:
            tripped = self._watchdog_event is not None
            if tripped:  # the watchdog damped while this tick stalled: this command is stale
                self.backend.send(self._damping_command())
            else:
                self.prev_command = q_cmd
                self.backend.send(MotorCommand(q=q_cmd, dq=z, kp=kp, kd=kd, tau=z))
        if tripped:
            self._latch_watchdog()

    def _latch_watchdog(self) -> None:
        """Damping for a watchdog trip, in the loop's thread."""
        if self._watchdog_event is not None and self.mode in (Mode.STAND_UP, Mode.RUN):
            self._fault(self._watchdog_event)

    def _policy_step(self, state: RobotState, now: float) -> bool:
        """One policy step; False if it faulted."""
        t0 = time.perf_counter()
        self._stage = "observation"
        obs = self.builder.build(state, self.frame, self.last_action)
        event = self.safety.check_observation(obs, self.builder.layout, now)
        if event is not None:
            self._fault(event)
            return False
        self._stage = "policy"
        action = self.bundle.act(obs)
        self._stage = "controller"
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.kp.shape:
            self._fault(
                SafetyEvent(
                    time=now,
                    kind="policy",
                    detail=f"policy action has shape {action.shape}, expected {self.kp.shape}",
                )
            )
            return False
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
            log.warning("fall detected at %.3f s", self._now)
        self._fallen = fallen

    def tick(self) -> Mode:
        """One command tick: read and check the state, step the policy when due, send a command.

        Never leaves the robot commanded after a failure: an exception in the observation or the
        policy becomes a fault (damping sent in this tick); one in the backend sends damping (if
        the backend still takes it) and is re-raised."""
        self._stage = "backend"
        try:
            return self._tick()
        except Exception as exc:
            kind = {"backend": "backend", "policy": "policy"}.get(self._stage, "exception")
            self._fail(exc, kind)
            if kind == "backend":
                raise
            return self.mode

    def _fail(self, exc: BaseException, kind: str) -> None:
        """Fault ``kind`` from an exception, then damping (raises if even that cannot be sent)."""
        where = {"backend": "the backend", "policy": "the policy"}.get(kind, "the controller")
        detail = f"{where} raised {type(exc).__name__}: {exc}"
        self._damped_exc = exc
        try:
            self._fault(SafetyEvent(time=self._now, kind=kind, detail=detail))
        finally:
            try:
                self._send_damping()
            except Exception as send_exc:
                log.error("damping could not be sent: %s: %s", type(send_exc).__name__, send_exc)
                self._damped_exc = send_exc  # as damped as it gets: run() must not retry
                raise send_exc from exc

    def _tick(self) -> Mode:
        self._alive = time.monotonic()
        now = self._clock()
        state = self.backend.latest_state()
        self._stage = "controller"
        self.ticks += 1
        if self._last_tick_at is not None:
            self.max_tick_gap_s = max(self.max_tick_gap_s, now - self._last_tick_at)
        self._last_tick_at = now
        self._latch_watchdog()
        if self.mode in (Mode.DAMPING, Mode.ESTOP):
            if self.safety.check_state(state, now) is None:
                self._last_q = state.joint_pos.astype(np.float64)
                self._count_falls(state)
            self._stage = "backend"
            self._send_damping()
            return self.mode
        if self.mode == Mode.IDLE:
            return self.mode
        event = self.safety.check_state(
            state, now, need_torso=self.bundle.metadata.state_estimation
        )
        if event is None:
            self._last_q = state.joint_pos.astype(np.float64)
            self._count_falls(state)
            event = self.safety.check_encoders(state, self.prev_command, now)
        if event is not None:
            self._fault(event)
            self._stage = "backend"
            self._send_damping()
            return self.mode
        if self.mode == Mode.STAND_UP:
            if self._stand is None:
                goal = self.builder.joint_pos_ref[self.cfg.start_frame].copy()
                self._stand = (now, state.joint_pos.astype(np.float64), goal)
                self.prev_command = state.joint_pos.astype(np.float64)
            t0, q_start, q_goal = self._stand
            s = 1.0 if self.cfg.stand_up_s <= 0 else min(1.0, (now - t0) / self.cfg.stand_up_s)
            self.target = q_start + s * (q_goal - q_start)
            if s >= 1.0 and self.cfg.auto_run:
                self._enter(Mode.RUN, "stand-up done", state)
        if self.mode == Mode.RUN and (self.ticks - 1 - self._run_tick0) % self.decimation == 0:
            if not self._policy_step(state, now):
                self._stage = "backend"
                self._send_damping()
                return self.mode
        self._stage = "backend"
        self._send_target(state)
        return self.mode

    # ------------------------------------------------------------ watchdog
    def _watchdog_wanted(self) -> bool:
        cfg = self.cfg
        if cfg.watchdog_s is None or cfg.watchdog_s <= 0:
            return False
        return getattr(self.backend, "clock", "wall") == "wall" or cfg.watchdog_sim_clock

    def _watch(self, stop: threading.Event) -> None:
        """The watchdog thread: damping while no tick has started for ``watchdog_s`` (wall)."""
        timeout = self.cfg.watchdog_s
        period = min(timeout / 4, 1.0 / self.bundle.metadata.control_hz)
        while not stop.wait(period):
            stalled = time.monotonic() - self._alive
            if stalled <= timeout or self.mode == Mode.IDLE:
                continue
            if self._watchdog_event is None:
                self.watchdog_trips += 1
                self._watchdog_event = SafetyEvent(
                    time=self._clock(),
                    kind="watchdog",
                    detail=f"control loop stalled: no tick for {stalled * 1e3:.0f} ms (> "
                    f"{timeout * 1e3:.0f} ms)",
                )
                log.warning("safety: watchdog: %s", self._watchdog_event.detail)
            if self._send_lock.acquire(timeout=period):
                try:
                    self.backend.send(self._damping_command())
                    self.watchdog_commands += 1
                except Exception as exc:  # the loop will see the backend fail too
                    log.error("watchdog: damping not sent: %s: %s", type(exc).__name__, exc)
                finally:
                    self._send_lock.release()

    # ------------------------------------------------------------ loop
    def run(self, duration_s: float, *, start: bool = True) -> dict:
        """Tick at 500 Hz for ``duration_s`` (s, backend clock) and return :meth:`summary`.

        Raises what the backend raised (after sending damping); an interrupt (Ctrl-C) e-stops
        first."""
        if start and self.mode == Mode.IDLE:
            self.start()
        stop, watchdog = threading.Event(), None
        self._alive = time.monotonic()
        if self._watchdog_wanted():
            watchdog = threading.Thread(
                target=self._watch, args=(stop,), name="meshmimic-watchdog", daemon=True
            )
            watchdog.start()
        try:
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
        except BaseException as exc:
            if exc is not self._damped_exc:  # tick() has damped for the exceptions it re-raises
                if isinstance(exc, Exception):
                    self._fail(exc, "backend")
                else:  # KeyboardInterrupt, SystemExit
                    self.estop(f"{type(exc).__name__} {exc}".strip())
            raise
        finally:
            stop.set()
            if watchdog is not None:
                watchdog.join(1.0)
        if self._watchdog_event is not None and self.mode in (Mode.STAND_UP, Mode.RUN):
            self._latch_watchdog()
            self._send_damping()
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
            "repeated_ticks": self.safety.repeated_ticks,
            "watchdog_trips": self.watchdog_trips,
            "policy_ms": {
                "median": round(float(np.median(pt)), 4),
                "p99": round(float(np.percentile(pt, 99)), 4),
            },
        }
