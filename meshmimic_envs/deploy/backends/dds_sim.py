"""The sim2sim simulator served over DDS: it speaks the G1's ``LowState_``/``LowCmd_`` so that the
real-robot code path (:class:`~.unitree_sdk2.UnitreeSdk2Backend`) runs end to end on one machine.

In real time it steps :class:`~.mujoco_sim.MujocoSim` (2 ms), applies the newest ``rt/lowcmd`` whose
CRC is right and whose ``mode_machine`` matches (others are counted and dropped), and publishes
``rt/lowstate`` (with CRC) after every step and the motion-capture torso odometry every
``mocap_every`` steps. It runs in its own process (:func:`start_simulator`), on DDS domain 1 and the
loopback interface by default, apart from a real robot's domain 0. ``LowState.tick`` counts
milliseconds of simulated time, as on the G1.

Fault injection on the wire (a test bench): ``drop_state_after_s`` stops the LowState stream (lost
DDS messages); :class:`StateFault` corrupts what LowState carries (a frozen state re-published, a
tick that jumps, a bad quaternion, NaN, stuck encoders). With ``reset_on_motors_off`` a LowCmd with
every motor off puts the robot back in its start pose (the simulator's clock goes on) and starts
the next episode of ``faults``; the record says, per episode, when the first corrupted state went
out and when the first damping command (``kp = 0`` everywhere) came in, in simulated time.

Episodes are numbered on the wire (0 first): every LowState carries its episode in
``reserve[0]``, every odometry in ``twist.covariance[1]``; a LowCmd carries the episode it was
computed in (``reserve[0]``), and a motors-off reset the episode it asks for. A reset is carried
out once (a resent one is answered with the state again), and a command of an earlier episode
is dropped (``stale_commands``), so a message crossing a reset cannot leak into the next episode.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from meshmimic_envs.deploy.backends import unitree_sdk2 as sdk2
from meshmimic_envs.deploy.backends.faults import freeze_joints
from meshmimic_envs.deploy.backends.mujoco_sim import MujocoSim, SimCfg
from meshmimic_envs.deploy.safety import TICK_S
from meshmimic_envs.errors import MeshMimicError, NameNotFound
from meshmimic_envs.robots import g1
from meshmimic_envs.scenes import load_scene

SIM_DOMAIN_ID = 1
SIM_MODE_MACHINE = 5
"""The ``mode_machine`` the simulated G1 reports (the controller must copy it back)."""


STATE_FAULT_KINDS = ("freeze", "tick_jump", "value", "nan", "stuck")


@dataclass(kw_only=True)
class StateFault:
    """A corruption of the published LowState from ``at_s`` after its episode's start on."""

    kind: str
    """``freeze``: tick and values stop changing, the message keeps going out; ``tick_jump``:
    ``params["by"]`` added to the tick; ``value``: ``params["field"]`` (``imu_quat``,
    ``imu_gyro``, ``joint_pos``, ``joint_vel``, ``joint_torque``) replaced by ``params["value"]``;
    ``nan``: ``params["field"][params["index"]]`` NaN; ``stuck``: the encoders of
    ``params["joints"]`` (None: all) keep their reading."""
    at_s: float
    """Simulated time after the episode's start, s."""
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.kind not in STATE_FAULT_KINDS:
            raise NameNotFound("state fault", self.kind, STATE_FAULT_KINDS)


@dataclass(kw_only=True)
class DdsSimCfg:
    """The DDS simulator (units per field)."""

    sim: SimCfg = field(default_factory=SimCfg)
    """Physics of the simulated robot."""
    domain_id: int = SIM_DOMAIN_ID
    """DDS domain."""
    interface: str = "lo"
    """Network interface."""
    state_every: int = 1
    """Physics steps between LowState messages (1: 500 Hz as on the G1; more where Python's DDS
    serialisation, 0.25-1 ms a message, cannot keep up)."""
    mocap_every: int = 2
    """Physics steps between torso odometry messages (2: 250 Hz, a motion-capture rate)."""
    sync: Literal["realtime", "lockstep"] = "realtime"
    """``realtime``: physics follows the wall clock; ``lockstep``: every received command advances
    physics by ``1 / lockstep_command_hz`` and then a state is published (so sim time counts
    commands, whatever the machine's load)."""
    lockstep_command_hz: float = 500.0
    """The controller's command rate in ``lockstep`` mode, Hz."""
    hold_until_first_command: bool = True
    """Freeze the physics (the robot hangs in its start pose) until the first command arrives."""
    drop_state_after_s: float | None = None
    """Sim time after which no LowState is published (fault injection), s; None: never."""
    drop_state_for_s: float = float("inf")
    """How long the LowState stream stays off, s."""
    max_duration_s: float = 600.0
    """The simulator stops by itself after this much wall time, s."""
    faults: tuple[StateFault | None, ...] = ()
    """Episode ``i``'s LowState corruption (None or beyond the tuple: none)."""
    reset_on_motors_off: bool = False
    """A LowCmd with every motor off (``mode = 0``) resets the robot to its start pose, held still
    until the next command, and starts the next episode (lockstep only)."""
    command_delay_s: float = 0.0
    """Wall time each command waits before it is stepped, the state before it re-published every
    50 ms meanwhile (a test bench, lockstep only), s."""
    reset_delay_s: float = 0.0
    """Wall time a reset waits before it is carried out, the pre-reset state re-published every
    50 ms meanwhile, as an idle simulator does (a test bench: a simulator slowed by the
    machine's load), s."""


class DdsSimulator:
    """A :class:`MujocoSim` behind DDS (see the module docstring). Call :meth:`serve` in its own
    process."""

    def __init__(self, cfg: DdsSimCfg, qpos0: np.ndarray, terrain=None, qvel0=None):
        self.cfg = cfg
        self.s = sdk2.init_dds(cfg.domain_id, cfg.interface)
        self.sim = MujocoSim(cfg.sim, terrain=terrain)
        self.qpos0 = np.asarray(qpos0, dtype=np.float64)
        self.qvel0 = None if qvel0 is None else np.asarray(qvel0, dtype=np.float64)
        self.sim.reset(self.qpos0, self.qvel0)
        self.episodes: list[dict] = []
        self._new_episode()
        self._closed = False
        self._first_command_at: tuple[float, float] | None = None  # (wall, sim time)
        self._inbox: list = []
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self.stats = {
            "commands": 0,
            "bad_crc": 0,
            "bad_mode_machine": 0,
            "states_published": 0,
            "states_dropped": 0,
            "stale_commands": 0,
            "reset_repeats": 0,
        }
        s = self.s
        self._state_msg, self._odom_msg = s.new_lowstate(), s.new_odometry()
        self._state_pub = s.ChannelPublisher(sdk2.LOWSTATE_TOPIC, s.LowState_)
        self._state_pub.Init()
        self._odom_pub = s.ChannelPublisher(sdk2.MOCAP_TOPIC, s.Odometry_)
        self._odom_pub.Init()
        self._cmd_sub = s.ChannelSubscriber(sdk2.LOWCMD_TOPIC, s.LowCmd_)
        self._cmd_sub.Init(self._on_lowcmd, 0)

    def _on_lowcmd(self, msg) -> None:
        if self._closed:
            return
        if not sdk2.crc_ok(msg):
            self.stats["bad_crc"] += 1
            return
        if int(msg.mode_machine) != SIM_MODE_MACHINE:
            self.stats["bad_mode_machine"] += 1
            return
        cmd = sdk2.command_from_lowcmd(msg)
        with self._lock:
            self._inbox.append((cmd, int(msg.reserve[0])))
            self._arrived.notify()
        self.stats["commands"] += 1
        if self._first_command_at is None:
            self._first_command_at = (time.monotonic(), self.sim.time)

    @property
    def episode(self) -> int:
        """The current episode's number (0 first)."""
        return len(self.episodes) - 1

    def _new_episode(self) -> None:
        i = len(self.episodes)
        self._fault = self.cfg.faults[i] if i < len(self.cfg.faults) else None
        self._frozen = None
        self.episodes.append(
            {
                "start_s": round(self.sim.time, 6),
                "fault": None if self._fault is None else self._fault.kind,
                "fault_at_s": None,
                "first_damping_s": None,
                "fell_at_s": None,
                "commands": 0,
            }
        )

    def _received(self, cmd) -> None:
        """Book-keeping of one command about to be applied at the current simulated time."""
        ep = self.episodes[-1]
        ep["commands"] += 1
        if ep["first_damping_s"] is None and cmd.enable and not np.any(cmd.kp):
            ep["first_damping_s"] = round(self.sim.time, 6)

    def _corrupt(self, state, tick: int):
        """The state and tick to publish under the episode's :class:`StateFault`."""
        fault, ep = self._fault, self.episodes[-1]
        if fault is None or self.sim.time < ep["start_s"] + fault.at_s - 1e-9:
            return state, tick
        if ep["fault_at_s"] is None:
            ep["fault_at_s"] = round(self.sim.time, 6)
        p = fault.params
        if fault.kind == "freeze":
            if self._frozen is None:
                self._frozen = (state, tick)
            return self._frozen
        if fault.kind == "tick_jump":
            return state, tick + int(p["by"])
        if fault.kind == "value":
            return replace(state, **{p["field"]: np.asarray(p["value"], dtype=np.float64)}), tick
        if fault.kind == "nan":
            value = np.array(getattr(state, p["field"]), dtype=np.float64)
            value[p.get("index", 0)] = np.nan
            return replace(state, **{p["field"]: value}), tick
        if self._frozen is None:  # stuck
            self._frozen = (state, tick)
        q = freeze_joints(state.joint_pos, self._frozen[0].joint_pos, p.get("joints"))
        return replace(state, joint_pos=q), tick

    def _publish(self, tick: int, *, both: bool | None = None) -> None:
        cfg, sim = self.cfg, self.sim
        t = sim.time
        dropped = (
            cfg.drop_state_after_s is not None
            and cfg.drop_state_after_s <= t < cfg.drop_state_after_s + cfg.drop_state_for_s
        )
        if both is None:
            send_state, send_mocap = tick % cfg.state_every == 0, tick % cfg.mocap_every == 0
        else:
            send_state = send_mocap = both
        if not (send_state or send_mocap):
            return
        tick = sent = int(round(t / TICK_S))  # milliseconds of simulated time, as on the G1
        state = sim.state(tick=tick)
        state, tick = self._corrupt(state, tick)
        if dropped:
            self.stats["states_dropped"] += int(send_state)
        else:
            if send_state:
                self._state_pub.Write(
                    sdk2.fill_lowstate(
                        self._state_msg, state, SIM_MODE_MACHINE, tick, self.episode, sent
                    )
                )
                self.stats["states_published"] += 1
            if send_mocap:
                self._odom_pub.Write(
                    sdk2.fill_odometry(
                        self._odom_msg, state.torso_pos_w, state.base_lin_vel_b, t, self.episode
                    )
                )

    def serve(self, stop: threading.Event | None = None, duration_s: float | None = None) -> dict:
        """Serve until ``stop`` is set or ``duration_s`` (wall) has passed; return a record."""
        sim, dt = self.sim, self.sim.cfg.timestep
        t0 = time.monotonic()
        limit = min(duration_s or self.cfg.max_duration_s, self.cfg.max_duration_s)
        tick, late = 0, 0
        self._publish(tick)
        t_next = t0
        if self.cfg.sync == "lockstep":
            steps = max(1, int(round(1.0 / (self.cfg.lockstep_command_hz * dt))))
            while not (stop is not None and stop.is_set()) and time.monotonic() - t0 < limit:
                with self._lock:
                    if not self._inbox:
                        self._arrived.wait(timeout=0.05)
                    inbox, self._inbox = self._inbox, []
                if not inbox:  # no command for 50 ms: keep the (frozen) state flowing
                    self._publish(tick, both=True)
                    continue
                # a backlog (a loaded machine) is stepped through, then published once
                for cmd, episode in inbox:
                    if self.cfg.reset_on_motors_off and not cmd.enable:
                        self._reset(episode, tick)
                        continue
                    if episode < self.episode:  # sent before a reset: not this episode's
                        self.stats["stale_commands"] += 1
                        continue
                    self._idle(self.cfg.command_delay_s, tick)
                    self._received(cmd)
                    sim.command(cmd)
                    sim.step(steps)
                    tick += steps
                self._publish(tick, both=True)
            wall = time.monotonic() - t0
            self.close()
            return self._record(wall, late)
        while not (stop is not None and stop.is_set()) and time.monotonic() - t0 < limit:
            with self._lock:
                inbox, self._inbox = self._inbox, []
            for cmd, _ in inbox:
                self._received(cmd)
                sim.command(cmd)
            if self.stats["commands"] or not self.cfg.hold_until_first_command:
                sim.step()
            tick += 1
            self._publish(tick)
            t_next += dt
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif (
                delay < -0.05
            ):  # too far behind (a loaded machine): slow the simulation down instead
                late += 1
                t_next = time.monotonic()
        wall = time.monotonic() - t0
        self.close()
        return self._record(wall, late)

    def _idle(self, wall_s: float, tick: int) -> None:
        """The test bench's slow simulator: wait ``wall_s``, re-publishing the state every 50 ms
        as the lockstep loop does while no command comes."""
        t_due = time.monotonic() + wall_s
        while time.monotonic() < t_due:
            self._publish(tick, both=True)
            time.sleep(min(0.05, max(t_due - time.monotonic(), 0.0)))

    def _reset(self, episode: int, tick: int) -> None:
        """A motors-off reset asking for ``episode`` (0: the next one, from a sender that does
        not number them): carried out once; a repeat is answered by the publish that follows."""
        if 0 < episode <= self.episode:
            self.stats["reset_repeats"] += 1
            return
        self._idle(self.cfg.reset_delay_s, tick)
        self.episodes[-1]["fell_at_s"] = self.sim.fell_at
        self.sim.reset(self.qpos0, self.qvel0, keep_time=True)
        self._new_episode()

    def _real_time_factor(self) -> float:
        """Simulated over wall time since the first command (before it the robot is held)."""
        if self._first_command_at is None:
            return 0.0
        wall0, sim0 = self._first_command_at
        wall = time.monotonic() - wall0
        return round((self.sim.time - sim0) / wall, 4) if wall > 0 else 0.0

    def _record(self, wall: float, late: int) -> dict:
        sim = self.sim
        return {
            **self.stats,
            "sync": self.cfg.sync,
            "sim_time_s": round(sim.time, 4),
            "wall_time_s": round(wall, 4),
            "real_time_factor": self._real_time_factor(),
            "late_resyncs": late,
            "fallen": bool(sim.fallen),
            "fell_at_s": sim.fell_at,
            "min_torso_height": round(sim.min_torso_height, 4),
            "torso_height": round(sim.torso_height(), 4),
            "episodes": [*self.episodes[:-1], {**self.episodes[-1], "fell_at_s": sim.fell_at}],
        }

    def close(self) -> None:
        """Stop taking commands; the channels are retired (see ``UnitreeSdk2Backend.close``)."""
        self._closed = True
        sdk2.retire(self._cmd_sub, self._state_pub, self._odom_pub)


def _serve_process(cfg: DdsSimCfg, qpos0, scene, ready, stop, results, qvel0=None) -> None:
    import sys

    sys.stdout = sys.stderr  # the SDK prints reader errors; the parent's stdout may carry JSON
    try:
        terrain = None
        if scene:
            terrain = load_scene(scene).terrain
        sim = DdsSimulator(cfg, qpos0, terrain=terrain, qvel0=qvel0)
        ready.set()
        results.put(sim.serve(stop))
    except BaseException as exc:  # report, so the parent does not wait forever
        results.put({"error": f"{type(exc).__name__}: {exc}"})
        ready.set()


class SimulatorProcess:
    """A :class:`DdsSimulator` in a child process; :meth:`stop` ends it and returns its record."""

    def __init__(
        self,
        cfg: DdsSimCfg,
        qpos0: np.ndarray,
        scene: str | None = None,
        *,
        qvel0: np.ndarray | None = None,
        ready_timeout_s: float = 60.0,
    ):
        ctx = mp.get_context("spawn")
        self._ready, self._stop, self._results = ctx.Event(), ctx.Event(), ctx.Queue()
        self.process = ctx.Process(
            target=_serve_process,
            name="meshmimic-sim2sim",
            daemon=True,
            args=(cfg, np.asarray(qpos0), scene, self._ready, self._stop, self._results, qvel0),
        )
        self.process.start()
        if not self._ready.wait(ready_timeout_s):
            self.process.terminate()
            raise MeshMimicError(f"the sim2sim simulator did not start within {ready_timeout_s} s")
        if not self._results.empty():
            record = self._results.get()
            self.process.join(5)
            raise MeshMimicError(f"the sim2sim simulator failed: {record.get('error')}")

    def stop(self, timeout_s: float = 20.0) -> dict:
        self._stop.set()
        try:
            record = self._results.get(timeout=timeout_s)
        except Exception:
            record = {"error": "no record from the simulator"}
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5)
        return record


def start_simulator(
    cfg: DdsSimCfg | None = None,
    qpos0: np.ndarray | None = None,
    scene: str | None = None,
    qvel0: np.ndarray | None = None,
) -> SimulatorProcess:
    """Start the DDS simulator in a child process (robot at ``qpos0``, default: G1 stance; moving
    with ``qvel0``, default: at rest)."""

    return SimulatorProcess(
        cfg or DdsSimCfg(), g1.default_qpos() if qpos0 is None else qpos0, scene, qvel0=qvel0
    )
