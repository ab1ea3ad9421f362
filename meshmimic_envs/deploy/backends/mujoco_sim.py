"""The sim2sim simulator: the G1 in MuJoCo with its own physics, driven like the real motors.

It differs from the training env on purpose: torque-controlled motors (the PD law runs here, at the
physics rate, from the latest received command: ``tau = kp (q* - q) + kd (dq* - dq) + tau_ff``,
clamped to the effort limit) instead of MuJoCo position actuators; a 2 ms step (500 Hz) instead of 5
ms; another foot friction; a command latency (motor delay); optional encoder noise. The robot stands
on a :class:`Terrain` (flat by default).

:class:`LockstepBackend` drives it from the controller in the same process, stepping physics as the
controller's clock advances (deterministic, faster than real time); :mod:`.dds_sim` serves it over
DDS.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import mujoco
import numpy as np

from meshmimic_envs.deploy.observation import RobotState
from meshmimic_envs.deploy.safety import TICK_S
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.robots import g1

ROBOT_PREFIX = "robot/"


@dataclass(kw_only=True)
class MotorCommand:
    """PD targets for the 29 joints (``JOINT_NAMES`` order), as one LowCmd carries them."""

    q: np.ndarray  # (29,) rad
    dq: np.ndarray  # (29,) rad/s
    kp: np.ndarray  # (29,) N m / rad
    kd: np.ndarray  # (29,) N m s / rad
    tau: np.ndarray  # (29,) N m feed-forward
    enable: bool = True
    """False: motors off (zero torque)."""

    @classmethod
    def damping(cls, q: np.ndarray, kd: np.ndarray) -> MotorCommand:
        """Damping mode: ``kp = 0``, velocity target 0, so ``tau = -kd dq``."""
        z = np.zeros(len(g1.JOINT_NAMES))
        return cls(
            q=np.asarray(q, dtype=np.float64).copy(),
            dq=z,
            kp=z.copy(),
            kd=np.asarray(kd, float),
            tau=z.copy(),
        )


@dataclass(kw_only=True)
class SimCfg:
    """Physics of the sim2sim simulator (units per field)."""

    timestep: float = 0.002
    """Physics step, s (the motors' PD law is evaluated every step)."""
    foot_friction: float = 0.8
    """Sliding friction of the foot collision capsules (the env trains with 0.6)."""
    motor_delay_s: float = 0.004
    """Latency from a command's arrival to the motors using it, s."""
    kp_scale: float = 1.0
    """Multiplier on each command's kp (a stiffer robot for tests that only need one standing),
    unitless."""
    kd_scale: float = 1.0
    """Multiplier on each command's kd, unitless."""
    encoder_noise: float = 0.0
    """Standard deviation of the joint position noise, rad."""
    gyro_noise: float = 0.0
    """Standard deviation of the gyro noise, rad/s."""
    fall_height: float = 0.4
    """Torso height below which the robot counts as fallen, m."""
    seed: int = 0
    """Noise seed."""
    actuation: str = "torque"
    """``"torque"``: motors take the PD torque computed here each physics step (the robot's
    motors); ``"position"``: the training env's MuJoCo position servos, with each command's kp and
    kd as their gains (the damping term integrated implicitly, as in the env). With ``timestep =
    0.005``, no delay and the env's friction (0.6), ``"position"`` is the env's physics: a check
    of the deploy path against the env, not a sim2sim."""


class MujocoSim:
    """The G1 on a terrain with torque-controlled motors (see the module docstring)."""

    def __init__(self, cfg: SimCfg | None = None, terrain=None):
        from meshmimic_envs.terrain import Terrain, compose_scene

        self.cfg = cfg = cfg or SimCfg()
        if cfg.actuation not in ("torque", "position"):
            raise InvalidConfig(
                f"SimCfg.actuation must be 'torque' or 'position', got {cfg.actuation!r}"
            )
        if cfg.actuation == "position":
            robot = g1.g1_spec(actuators=True)  # the env's servos (gains set per command)
        else:
            robot = g1.g1_spec(actuators=False)
            for i, name in enumerate(g1.JOINT_NAMES):
                act = robot.add_actuator(
                    name=name.removesuffix("_joint"),
                    target=name,
                    trntype=mujoco.mjtTrn.mjTRN_JOINT,
                )
                act.gear = [1, 0, 0, 0, 0, 0]
                act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
                act.ctrlrange = [-g1.EFFORT_LIMIT[i], g1.EFFORT_LIMIT[i]]
        spec = compose_scene(terrain if terrain is not None else Terrain.flat(), robot_spec=robot)
        spec.option.timestep = cfg.timestep
        self.model = m = spec.compile()
        self.data = mujoco.MjData(m)
        for i in range(m.ngeom):
            name = m.geom(i).name
            if name.startswith(ROBOT_PREFIX) and "_foot" in name and name.endswith("_collision"):
                m.geom_friction[i, 0] = cfg.foot_friction
        jnt = [m.joint(ROBOT_PREFIX + j) for j in g1.JOINT_NAMES]
        self.qadr = np.array([j.qposadr[0] for j in jnt])
        self.vadr = np.array([j.dofadr[0] for j in jnt])
        root = m.joint(m.body(ROBOT_PREFIX + g1.ROOT_BODY).jntadr[0])
        self.root_q, self.root_v = int(root.qposadr[0]), int(root.dofadr[0])
        self.act = np.array(  # both actuator sets are named after their joint, less "_joint"
            [m.actuator(ROBOT_PREFIX + j.removesuffix("_joint")).id for j in g1.JOINT_NAMES]
        )
        self.torso = m.body(ROBOT_PREFIX + g1.ANCHOR_BODY).id
        self.pelvis = m.body(ROBOT_PREFIX + g1.ROOT_BODY).id
        self.effort = g1.EFFORT_LIMIT.copy()
        self.rng = np.random.default_rng(cfg.seed)
        self.reset(g1.default_qpos())

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(
        self, qpos: np.ndarray, qvel: np.ndarray | None = None, *, keep_time: bool = False
    ) -> None:
        """Put the robot at ``qpos`` (36,): root xyz, root quat wxyz, joints; motors off.
        ``keep_time``: the clock goes on from where it is (a robot put back on the test stand)."""
        m, d = self.model, self.data
        t = float(d.time)
        mujoco.mj_resetData(m, d)
        if keep_time:
            d.time = t
        d.qpos[self.root_q : self.root_q + 7] = qpos[:7]
        d.qpos[self.qadr] = qpos[7:]
        if qvel is not None:
            d.qvel[self.root_v : self.root_v + 6] = qvel[:6]
            d.qvel[self.vadr] = qvel[6:]
        mujoco.mj_forward(m, d)
        self._pending: deque[tuple[float, MotorCommand]] = deque()
        self._active: MotorCommand | None = None
        self.fallen = False
        self.fell_at: float | None = None
        """Simulated time at which the torso first went under ``fall_height``, s."""
        self.min_torso_height = float(d.xpos[self.torso, 2])

    def command(self, cmd: MotorCommand, received_at: float | None = None) -> None:
        """Queue a command; the motors use it from ``received_at + motor_delay_s`` (default now)."""
        t = self.time if received_at is None else received_at
        self._pending.append((t + self.cfg.motor_delay_s, cmd))

    def torques(self) -> np.ndarray:
        """The motors' PD torques (29,) N m for the active command, clamped to the effort limits."""
        d, cmd = self.data, self._active
        if cmd is None or not cmd.enable:
            return np.zeros(len(g1.JOINT_NAMES))
        q, dq = d.qpos[self.qadr], d.qvel[self.vadr]
        kp, kd = cmd.kp * self.cfg.kp_scale, cmd.kd * self.cfg.kd_scale
        tau = kp * (cmd.q - q) + kd * (cmd.dq - dq) + cmd.tau
        return np.clip(tau, -self.effort, self.effort)

    def step(self, n: int = 1) -> None:
        """``n`` physics steps, each with the PD law evaluated on the newest command due by then."""
        d = self.data
        for _ in range(n):
            while self._pending and self._pending[0][0] <= d.time + 1e-12:
                self._active = self._pending.popleft()[1]
                if self.cfg.actuation == "position":
                    self._set_servos(self._active)
            if self.cfg.actuation == "torque":
                d.ctrl[self.act] = self.torques()
            mujoco.mj_step(self.model, d)
            h = float(d.xpos[self.torso, 2])
            self.min_torso_height = min(self.min_torso_height, h)
            if h < self.cfg.fall_height and not self.fallen:
                self.fallen, self.fell_at = True, float(d.time)

    def _set_servos(self, cmd: MotorCommand) -> None:
        """Position-servo mode: gains ``kp, kd`` of ``cmd`` on the servos, target ``q``; the
        ``kd dq* + tau`` part of the PD law as an applied joint force."""
        m, d = self.model, self.data
        if not cmd.enable:
            kp = kd = np.zeros(len(g1.JOINT_NAMES))
            q, ff = d.qpos[self.qadr], np.zeros(len(g1.JOINT_NAMES))
        else:
            kp, kd = cmd.kp * self.cfg.kp_scale, cmd.kd * self.cfg.kd_scale
            q, ff = cmd.q, kd * cmd.dq + cmd.tau
        m.actuator_gainprm[self.act, 0] = kp
        m.actuator_biasprm[self.act, 1] = -kp
        m.actuator_biasprm[self.act, 2] = -kd
        d.ctrl[self.act] = q
        d.qfrc_applied[self.vadr] = ff

    def torso_height(self) -> float:
        return float(self.data.xpos[self.torso, 2])

    def state(self, stamp: float | None = None, tick: int = 0) -> RobotState:
        """The sensors: encoders, pelvis IMU (quaternion wxyz, gyro), motion-capture torso position,
        and the true pelvis velocity (what a state estimator would give)."""
        d, cfg = self.data, self.cfg
        # after mj_step, xpos/xmat still hold the poses the step started from: bring them to qpos
        mujoco.mj_kinematics(self.model, d)
        q = d.qpos[self.qadr].copy()
        gyro = d.qvel[
            self.root_v + 3 : self.root_v + 6
        ].copy()  # free joint: angular velocity in the body frame
        if cfg.encoder_noise:
            q += self.rng.normal(0.0, cfg.encoder_noise, q.shape)
        if cfg.gyro_noise:
            gyro += self.rng.normal(0.0, cfg.gyro_noise, 3)
        pelvis_mat = d.xmat[self.pelvis].reshape(3, 3)
        return RobotState(
            joint_pos=q,
            joint_vel=d.qvel[self.vadr].copy(),
            imu_quat=d.qpos[self.root_q + 3 : self.root_q + 7].copy(),
            imu_gyro=gyro,
            joint_torque=d.actuator_force[self.act].copy(),
            torso_pos_w=d.xpos[self.torso].copy(),
            base_lin_vel_b=d.qvel[self.root_v : self.root_v + 3] @ pelvis_mat,
            stamp=self.time if stamp is None else stamp,
            tick=tick,
        )


class LockstepBackend:
    """The controller's backend over an in-process :class:`MujocoSim`: its clock is simulation time.

    ``sleep_until(t)`` steps physics up to ``t``; a state is read out after every physics step, as
    the G1 publishes LowState at 500 Hz, with the G1's millisecond ``tick``.
    """

    name = "sim2sim-lockstep"
    clock = "sim"
    """The controller's clock is simulation time (a stalled loop stalls the robot too)."""

    def __init__(self, sim: MujocoSim):
        self.sim = sim
        self._state = sim.state(tick=self._tick_now())

    def _tick_now(self) -> int:
        return int(round(self.sim.time / TICK_S))

    def now(self) -> float:
        return self.sim.time

    def latest_state(self) -> RobotState | None:
        return self._state

    def send(self, cmd: MotorCommand) -> None:
        self.sim.command(cmd)

    def sleep_until(self, t: float) -> None:
        sim = self.sim
        while sim.time < t - 1e-9:
            sim.step()
            self._state = sim.state(tick=self._tick_now())

    def close(self) -> None:
        pass
