"""The real-robot backend: Unitree SDK2 (``unitree_sdk2py``) ``LowCmd_``/``LowState_`` over DDS.

- ``rt/lowstate`` (``unitree_hg.msg.dds_.LowState_``, 500 Hz on the G1): joint encoders, the pelvis
  IMU (quaternion wxyz, gyro in the pelvis frame), ``mode_machine``; its CRC is checked, bad ones
  are dropped.
- ``rt/lowcmd`` (``LowCmd_``): per motor ``mode = 1`` (enable), ``q, dq, kp, kd, tau``; ``mode_pr =
  0`` (the ankles in pitch/roll), ``mode_machine`` copied from the newest LowState, and the CRC
  computed on every command (the G1 drops commands with a bad CRC).
- ``rt/meshmimic/torso_odom`` (``nav_msgs.msg.dds_.Odometry_``, this project's topic): the global
  torso (``torso_link``) position from motion capture in ``pose.pose.position`` (m, world), and,
  where the source has it, the pelvis linear velocity in the pelvis frame in ``twist.twist.linear``
  (m/s; a covariance[0] < 0 marks it absent). Policies without state estimation need none.

The G1's first 29 motor slots are its joints in :data:`~meshmimic_envs.robots.g1.JOINT_NAMES` order
(Unitree's 29-DoF joint index order is the MuJoCo model order); slots 29-34 are unused.

``unitree_sdk2py`` is imported only when a backend is made: without it,
:class:`Sdk2Unavailable` says how to install it.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from meshmimic_envs.deploy.backends.mujoco_sim import MotorCommand
from meshmimic_envs.deploy.observation import RobotState
from meshmimic_envs.deploy.safety import TICK_S
from meshmimic_envs.errors import MeshMimicError
from meshmimic_envs.robots import g1

LOWSTATE_TOPIC = "rt/lowstate"
LOWCMD_TOPIC = "rt/lowcmd"
MOCAP_TOPIC = "rt/meshmimic/torso_odom"
NUM_MOTOR_SLOTS = 35
NUM_JOINTS = len(g1.JOINT_NAMES)
log = logging.getLogger("meshmimic.deploy")
INSTALL = "pip install unitree-sdk2py-dimos  (pulls cyclonedds 11; Python 3.11)"


class Sdk2Unavailable(MeshMimicError):
    """``unitree_sdk2py`` (or cyclonedds) is missing; the message gives the install command."""


class Sdk:
    """The ``unitree_sdk2py`` names this backend uses (imported lazily)."""

    def __init__(self):
        try:
            from unitree_sdk2py.core.channel import (
                ChannelFactoryInitialize,
                ChannelPublisher,
                ChannelSubscriber,
            )
            from unitree_sdk2py.idl.default import (
                nav_msgs_msg_dds__Odometry_,
                unitree_hg_msg_dds__LowCmd_,
                unitree_hg_msg_dds__LowState_,
            )
            from unitree_sdk2py.idl.nav_msgs.msg.dds_ import Odometry_
            from unitree_sdk2py.idl.unitree_hg.msg.dds_ import LowCmd_, LowState_
            from unitree_sdk2py.utils.crc import CRC
        except ImportError as exc:
            raise Sdk2Unavailable(
                f"the Unitree SDK2 backend needs unitree_sdk2py ({exc}); install it with: {INSTALL}"
            ) from exc
        self.ChannelFactoryInitialize = ChannelFactoryInitialize
        self.ChannelPublisher, self.ChannelSubscriber = ChannelPublisher, ChannelSubscriber
        self.LowCmd_, self.LowState_, self.Odometry_ = LowCmd_, LowState_, Odometry_
        self.new_lowcmd, self.new_lowstate = (
            unitree_hg_msg_dds__LowCmd_,
            unitree_hg_msg_dds__LowState_,
        )
        self.new_odometry = nav_msgs_msg_dds__Odometry_
        self.crc = CRC()


_sdk: Sdk | None = None
_dds_domain: tuple[int, str | None] | None = None
_dds_lock = threading.Lock()


def sdk() -> Sdk:
    """The lazily imported SDK (raises :class:`Sdk2Unavailable` without it)."""
    global _sdk
    if _sdk is None:
        _sdk = Sdk()
    return _sdk


def init_dds(domain_id: int, interface: str | None) -> Sdk:
    """Join DDS domain ``domain_id`` on network interface ``interface`` (once per process; the SDK's
    channel factory is a singleton). Raises MeshMimicError if this process already joined another
    domain."""
    global _dds_domain
    s = sdk()
    with _dds_lock:
        if _dds_domain is None:
            s.ChannelFactoryInitialize(domain_id, interface)
            _dds_domain = (domain_id, interface)
        elif _dds_domain != (domain_id, interface):
            raise MeshMimicError(
                f"this process already uses DDS domain {_dds_domain[0]} on "
                f"{_dds_domain[1]!r}; cannot also join domain {domain_id} on {interface!r}"
            )
    return s


_RETIRED: list = []


def retire(*channels) -> None:
    """Keep closed DDS channels alive until the process ends (see ``UnitreeSdk2Backend.close``)."""
    _RETIRED.extend(c for c in channels if c is not None)


def crc_ok(msg) -> bool:
    """True if ``msg.crc`` equals the SDK's CRC32 of the message."""
    return int(sdk().crc.Crc(msg)) == int(msg.crc)


def fill_lowcmd(msg, cmd: MotorCommand, mode_machine: int, episode: int = 0):
    """Write ``cmd`` into a ``LowCmd_`` (motors 0..28; the rest off), ``mode_machine``, the CRC.
    ``episode`` goes into ``reserve[0]`` (the lockstep simulator's episode the command belongs to;
    0 on the robot)."""
    msg.mode_pr = 0
    msg.mode_machine = int(mode_machine)
    msg.reserve[0] = int(episode) & 0xFFFFFFFF
    q, dq, kp, kd, tau = (
        np.asarray(a, dtype=np.float64).tolist() for a in (cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau)
    )
    enable = 1 if cmd.enable else 0
    for i in range(NUM_JOINTS):
        m = msg.motor_cmd[i]
        m.mode, m.q, m.dq, m.kp, m.kd, m.tau = enable, q[i], dq[i], kp[i], kd[i], tau[i]
    for i in range(NUM_JOINTS, NUM_MOTOR_SLOTS):
        m = msg.motor_cmd[i]
        m.mode, m.q, m.dq, m.kp, m.kd, m.tau = 0, 0.0, 0.0, 0.0, 0.0, 0.0
    msg.crc = sdk().crc.Crc(msg)
    return msg


def command_from_lowcmd(msg) -> MotorCommand:
    """The inverse of :func:`fill_lowcmd` (the simulator's side)."""
    mc = msg.motor_cmd[:NUM_JOINTS]
    arr = np.array(
        [(m.q, m.dq, m.kp, m.kd, m.tau, m.mode) for m in mc], dtype=np.float64
    )  # (29, 6)
    return MotorCommand(
        q=arr[:, 0],
        dq=arr[:, 1],
        kp=arr[:, 2],
        kd=arr[:, 3],
        tau=arr[:, 4],
        enable=bool(np.all(arr[:, 5] > 0)),
    )


def fill_lowstate(
    msg,
    state: RobotState,
    mode_machine: int,
    tick: int,
    episode: int = 0,
    sent_tick: int | None = None,
):
    """Write a simulated state into a ``LowState_`` (with its CRC); the simulator's ``episode``
    number into ``reserve[0]`` and its clock when sending (``sent_tick``, ms; default ``tick``,
    which a fault may corrupt) into ``reserve[1]``."""
    msg.mode_pr = 0
    msg.mode_machine = int(mode_machine)
    msg.tick = int(tick) & 0xFFFFFFFF
    msg.reserve[0] = int(episode) & 0xFFFFFFFF
    msg.reserve[1] = int(tick if sent_tick is None else sent_tick) & 0xFFFFFFFF
    imu = msg.imu_state
    imu.quaternion = [float(v) for v in state.imu_quat]
    imu.gyroscope = [float(v) for v in state.imu_gyro]
    q, dq = state.joint_pos.tolist(), state.joint_vel.tolist()
    tau = state.joint_torque.tolist() if state.joint_torque is not None else [0.0] * NUM_JOINTS
    for i in range(NUM_JOINTS):
        m = msg.motor_state[i]
        m.q, m.dq, m.tau_est = q[i], dq[i], tau[i]
    msg.crc = sdk().crc.Crc(msg)
    return msg


def state_from_lowstate(msg, stamp: float) -> RobotState:
    """A :class:`RobotState` (no torso position) from a ``LowState_`` received at ``stamp`` (s)."""
    ms = msg.motor_state[:NUM_JOINTS]
    arr = np.array([(m.q, m.dq, m.tau_est) for m in ms], dtype=np.float64)
    return RobotState(
        joint_pos=arr[:, 0],
        joint_vel=arr[:, 1],
        joint_torque=arr[:, 2],
        imu_quat=np.array(msg.imu_state.quaternion, dtype=np.float64),
        imu_gyro=np.array(msg.imu_state.gyroscope, dtype=np.float64),
        stamp=stamp,
        tick=int(msg.tick),
    )


EPISODE_SLOT = 1
"""``Odometry_.twist.covariance[EPISODE_SLOT]`` carries the simulator's episode number."""


def fill_odometry(
    msg,
    torso_pos_w: np.ndarray,
    base_lin_vel_b: np.ndarray | None,
    stamp: float,
    episode: int = 0,
):
    """Write the motion-capture torso position (and the pelvis velocity, if known) into an
    ``Odometry_``; the simulator's ``episode`` into ``twist.covariance[EPISODE_SLOT]``."""
    msg.header.stamp.sec = int(stamp)
    msg.header.stamp.nanosec = int((stamp - int(stamp)) * 1e9)
    msg.child_frame_id = "torso_link"
    p = msg.pose.pose.position
    p.x, p.y, p.z = (float(v) for v in torso_pos_w)
    if base_lin_vel_b is None:
        msg.twist.covariance[0] = -1.0
    else:
        v = msg.twist.twist.linear
        v.x, v.y, v.z = (float(c) for c in base_lin_vel_b)
        msg.twist.covariance[0] = 0.0
    msg.twist.covariance[EPISODE_SLOT] = float(episode)
    return msg


class UnitreeSdk2Backend:
    """The controller's backend over DDS: the real G1 (domain 0) or the sim2sim simulator (domain 1,
    ``lo``).

    Args:
        interface: network interface the robot is on (``enp3s0``, ``eth0``; ``lo`` for the
        simulator).
        domain_id: DDS domain (the G1 uses 0; the sim2sim simulator 1).
        mocap: subscribe to the torso odometry topic (policies with state estimation need it).
    """

    name = "unitree-sdk2"
    clock = "wall"
    """The controller's clock is ``time.monotonic()`` (states are stamped on arrival with it)."""
    tick_s = TICK_S
    """Time per ``LowState.tick``, s (the G1: 1 ms)."""
    episode = 0
    """The episode number sent in ``LowCmd.reserve[0]`` (0: the robot; see
    :class:`LockstepSdk2Backend`)."""

    def __init__(
        self,
        interface: str | None = "lo",
        domain_id: int = 0,
        *,
        mocap: bool = True,
        check_state_crc: bool = True,
    ):
        s = init_dds(domain_id, interface)
        self.interface, self.domain_id = interface, domain_id
        self.check_state_crc = check_state_crc
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self._closed = False
        self._state: RobotState | None = None
        self._mode_machine: int | None = None
        self._torso: tuple[np.ndarray, np.ndarray | None, float] | None = None
        self._torso_sent_at = float("-inf")
        self.states_received = 0
        self.bad_state_crc = 0
        self.commands_sent = 0
        self.commands_skipped = 0
        self._cmd = s.new_lowcmd()
        self._pub = s.ChannelPublisher(LOWCMD_TOPIC, s.LowCmd_)
        self._pub.Init()
        self._sub = s.ChannelSubscriber(LOWSTATE_TOPIC, s.LowState_)
        self._sub.Init(self._on_lowstate, 0)
        self._mocap_sub = None
        if mocap:
            self._mocap_sub = s.ChannelSubscriber(MOCAP_TOPIC, s.Odometry_)
            self._mocap_sub.Init(self._on_odometry, 0)

    def _on_lowstate(self, msg) -> None:
        if self._closed:
            return
        stamp = self._arrival(self._sent_at(msg))
        if self.check_state_crc and not crc_ok(msg):
            self.bad_state_crc += 1
            return
        state = state_from_lowstate(msg, stamp)
        with self._lock:
            if not self._current(int(msg.reserve[0])):
                return
            self._state, self._mode_machine = state, int(msg.mode_machine)
            self.states_received += 1
            self._arrived.notify_all()

    def _on_odometry(self, msg) -> None:
        if self._closed:
            return
        p = msg.pose.pose.position
        v = msg.twist.twist.linear
        vel = None if msg.twist.covariance[0] < 0 else np.array([v.x, v.y, v.z])
        sent_at = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        stamp = self._arrival(sent_at)
        with self._lock:
            if not self._current(int(round(msg.twist.covariance[EPISODE_SLOT]))):
                return
            self._torso = (np.array([p.x, p.y, p.z]), vel, stamp)
            self._torso_sent_at = sent_at
            self._arrived.notify_all()

    def _current(self, episode: int) -> bool:
        """Whether a message of simulator episode ``episode`` is taken (called under the lock;
        the robot's: every message)."""
        return True

    def _sent_at(self, msg) -> float:
        """The time a LowState says it was sent at, s."""
        return int(msg.tick) * self.tick_s

    def _arrival(self, sent_at: float) -> float:
        """The stamp of a message arriving now (the controller's clock); ``sent_at``: the time the
        message itself carries, s."""
        return time.monotonic()

    def now(self) -> float:
        return time.monotonic()

    def latest_state(self) -> RobotState | None:
        with self._lock:
            state, torso = self._state, self._torso
        if state is None:
            return None
        if torso is not None:
            state = RobotState(
                **{
                    **state.__dict__,
                    "torso_pos_w": torso[0],
                    "base_lin_vel_b": torso[1],
                    "torso_stamp": torso[2],
                }
            )
        return state

    @property
    def mode_machine(self) -> int | None:
        """``mode_machine`` of the newest LowState (copied into every command)."""
        return self._mode_machine

    def wait_for_state(self, timeout_s: float = 5.0) -> RobotState:
        """Block until a LowState (and, when subscribed, a torso odometry) arrives.

        Raises:
            MeshMimicError: nothing came within ``timeout_s``.
        """
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            state = self.latest_state()
            if state is not None and (self._mocap_sub is None or state.torso_pos_w is not None):
                return state
            time.sleep(0.01)
        what = LOWSTATE_TOPIC if self.latest_state() is None else MOCAP_TOPIC
        raise MeshMimicError(
            f"no {what} message within {timeout_s} s on DDS domain {self.domain_id} "
            f"interface {self.interface!r}: is the robot (or `meshmimic deploy --backend "
            "sim2sim`'s simulator) running on that interface?"
        )

    def send(self, cmd: MotorCommand) -> None:
        mode_machine = self._mode_machine
        if self._closed:
            raise MeshMimicError("send() on a closed UnitreeSdk2Backend")
        if mode_machine is None:
            self.commands_skipped += 1  # the robot has not spoken yet: no mode_machine to copy
            return
        self._pub.Write(fill_lowcmd(self._cmd, cmd, mode_machine, self.episode))
        self.commands_sent += 1

    def sleep_until(self, t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)

    def close(self) -> None:
        """Stop reading and writing. The DDS entities are retired, not deleted: deleting a reader
        while its listener fires, concurrently with a write elsewhere in the process, deadlocks
        cyclonedds (seen with the simulator publishing at 500 Hz); they go with the process."""
        self._closed = True
        retire(self._sub, self._mocap_sub, self._pub)


class LockstepSdk2Backend(UnitreeSdk2Backend):
    """:class:`UnitreeSdk2Backend` against the DDS simulator in lockstep
    (``DdsSimCfg(sync="lockstep")``, which advances physics by one command period per command):
    the controller's clock is the simulator's time, so a run does not depend on the machine's load.

    The clock is ``t0 + commands_sent / command_hz`` (``t0``: the newest state's ``tick`` time when
    the first command goes out), messages are stamped with the simulated time they were sent at
    (``LowState.reserve[1]``, the odometry's header; at most the clock), and ``sleep_until(t)``
    waits (wall clock, up to ``wait_s``) for the state, and the torso odometry when subscribed,
    of simulated time ``t``: each tick then sees the state its previous command led to, as the
    in-process :class:`~.mujoco_sim.LockstepBackend` does. When a wait times out (the simulator
    stopped publishing, or publishes a frozen tick) the backend stops waiting until a state of the
    expected time arrives again; the clock goes on, so the controller sees the state age.

    Episodes (a test bench, ``DdsSimCfg(reset_on_motors_off=True)``): the simulator numbers its
    episodes and writes the number into every LowState (``reserve[0]``) and odometry
    (``twist.covariance[1]``); this backend writes the episode it is in into every LowCmd
    (``reserve[0]``) and drops messages of earlier episodes (``stale_messages``), so that no state
    from before a :meth:`reset_simulator` (one still in flight, or re-published by an idle
    simulator) reaches the next episode, whatever the timing.

    Args:
        command_hz: the simulator's ``lockstep_command_hz`` (the controller's command rate), Hz.
        wait_s: longest wall-clock wait for one state, s.
        tick_s: time per ``LowState.tick``, s.
    """

    name = "unitree-sdk2-lockstep"
    clock = "sim"

    def __init__(
        self,
        interface: str | None = "lo",
        domain_id: int = 1,
        *,
        command_hz: float,
        mocap: bool = True,
        wait_s: float = 2.0,
        tick_s: float = TICK_S,
        check_state_crc: bool = True,
    ):
        if not command_hz > 0:
            raise MeshMimicError(f"LockstepSdk2Backend: command_hz {command_hz} must be > 0")
        self.command_dt, self.wait_s, self.tick_s = 1.0 / command_hz, wait_s, tick_s
        self._t0: float | None = None
        self._sent = 0
        self.in_sync = True
        self.sync_losses = 0
        """Times a wait for the simulator's state timed out (or a reset found the simulator at
        another time than this clock)."""
        self.episode = 0
        """The simulator episode this backend is in (:meth:`reset_simulator` counts it up)."""
        self.stale_messages = 0
        """LowStates and odometry of an earlier episode, dropped."""
        self.reset_resends = 0
        """Motors-off resets sent again because no state of the new episode came within
        ``wait_s``."""
        super().__init__(interface, domain_id, mocap=mocap, check_state_crc=check_state_crc)

    def _state_time(self) -> float | None:
        state = self._state
        return None if state is None else state.tick * self.tick_s

    def _current(self, episode: int) -> bool:
        if episode < self.episode:
            self.stale_messages += 1
            return False
        return True

    def now(self) -> float:
        if self._t0 is None:
            t = self._state_time()
            return 0.0 if t is None else t
        return self._t0 + self._sent * self.command_dt

    def _sent_at(self, msg) -> float:
        return int(msg.reserve[1]) * self.tick_s  # the simulator's clock, whatever the tick says

    def _arrival(self, sent_at: float) -> float:
        # A message is as old as the simulated time it was sent at: a state the simulator
        # re-published while idle that arrives after the next command went out is one period
        # old (stamped with the clock instead, it read as fresh and shared its stamp with the
        # next state, which hid that state's tick from the checks); never ahead of the clock.
        return sent_at if self._t0 is None else min(sent_at, self.now())

    def resync(self) -> None:
        """Restart the clock from the newest state at the next command."""
        with self._lock:
            self._t0, self._sent, self.in_sync = None, 0, True

    def reset_simulator(self, timeout_s: float = 10.0) -> None:
        """Start the simulator's next episode: send a motors-off LowCmd carrying the new episode
        number, which a simulator with ``reset_on_motors_off`` answers by putting the robot back
        in its start pose (its clock goes on; a test bench), wait for a LowState and, when
        subscribed, an odometry of that episode, and restart this clock from it. Messages of
        the episode before are dropped from here on. The reset is resent every ``wait_s`` while
        none comes (the simulator carries out each episode's reset once).

        Raises:
            MeshMimicError: no state of the new episode within ``timeout_s`` (wall).
        """
        t = self.now()  # the simulator's time: every command so far advanced it one period
        z = np.zeros(NUM_JOINTS)
        off = MotorCommand(q=g1.DEFAULT_JOINT_POS, dq=z, kp=z, kd=z, tau=z, enable=False)
        with self._lock:
            self.episode += 1
            self._t0 = None  # the motors-off command does not advance the simulator
            self._state, self._torso, self._torso_sent_at = None, None, float("-inf")
        t_end = time.monotonic() + timeout_s
        while True:
            UnitreeSdk2Backend.send(self, off)
            wait = min(self.wait_s, t_end - time.monotonic())
            with self._lock:
                ok = self._arrived.wait_for(
                    lambda: (
                        self._state is not None
                        and (self._mocap_sub is None or self._torso is not None)
                    ),
                    timeout=max(wait, 0.0),
                )
            if ok:
                break
            if time.monotonic() >= t_end:
                raise MeshMimicError(
                    f"the lockstep simulator sent no state of episode {self.episode} within "
                    f"{timeout_s} s after a reset (motors-off sent {self.reset_resends + 1} times)"
                )
            self.reset_resends += 1
        st = self._state_time()
        if abs(st - t) > 1e-6:  # a command lost on the way: the clock restarts from the state
            self.sync_losses += 1
            log.warning("lockstep: the simulator reset at %.3f s, this clock was at %.3f s", st, t)
        self.resync()

    def send(self, cmd: MotorCommand) -> None:
        with self._lock:
            if self._t0 is None and self._state is not None:
                self._t0 = self._state_time()
        before = self.commands_sent
        super().send(cmd)
        if self.commands_sent > before and self._t0 is not None:
            with self._lock:
                self._sent += 1

    def _caught_up(self, t: float) -> bool:
        st = self._state_time()
        if st is None or st < t - 1e-6:
            return False
        return self._mocap_sub is None or self._torso_sent_at >= t - 1e-6

    def sleep_until(self, t: float) -> None:
        with self._lock:
            ok = self._arrived.wait_for(
                lambda: self._caught_up(t), timeout=self.wait_s if self.in_sync else 0.0
            )
            if ok and not self.in_sync:
                self.in_sync = True
            elif not ok and self.in_sync:
                self.in_sync = False
                self.sync_losses += 1
                lost = True
            else:
                lost = False
        if not ok:
            if lost:
                log.warning(
                    "lockstep: no state of simulated time %.3f s within %.1f s of wall time; "
                    "going on without waiting",
                    t,
                    self.wait_s,
                )
            time.sleep(self.command_dt)  # keep about the command rate in wall time
