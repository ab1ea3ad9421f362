"""Every controller fault ends in damping within one control period, in process (the MuJoCo sim2sim
in lockstep) and over DDS (the simulator in its own process, loopback, lockstep, the controller on
the simulator's clock through ``LockstepSdk2Backend``).

Each case injects one fault into a robot that stands and replays a swaying clip, then checks: the
fault kind; the first damping command (``kp = 0``) goes out in the tick the fault is detected; and
that tick is at most one control period (20 ms at 50 Hz) after the fault became detectable (the
first corrupted state, plus the stale timeout for a frozen one, plus the window of the stuck-encoder
check). All times are simulated time (sim ticks), never the wall clock. Over DDS, corruptions that a
LowState can carry (a frozen or jumping tick, a bad quaternion, NaN, stuck encoders, torques) are
made by the simulator on the wire; those it cannot (a 28-value or (1, 29) joint array, an object
array, a raising backend) by a ``FaultInjector`` around the DDS backend.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from test_deploy import DDS_DOMAIN, STIFF, sway_clip

from meshmimic_envs.clips import qpos_from_clip
from meshmimic_envs.deploy.backends.faults import FaultInjector, InjectedFault
from meshmimic_envs.deploy.backends.mujoco_sim import LockstepBackend, MotorCommand, MujocoSim
from meshmimic_envs.deploy.bundle import load_bundle
from meshmimic_envs.deploy.controller import ControllerCfg, G1Controller, Mode
from meshmimic_envs.deploy.export import export_reference_replay
from meshmimic_envs.deploy.safety import SafetyCfg, tilt_angle
from meshmimic_envs.robots import g1

COMMAND_HZ = 50.0
PERIOD = 1.0 / COMMAND_HZ  # one control period, s
FAULT_AT = 0.6  # s after the start: stand-up (0.2 s) done, 0.4 s of replay
SAFETY = SafetyCfg()
STUCK_FRAME = 137  # the stand-up goes from frame 0's pose to this one's: the arms move 0.2 rad


class FlakySession:
    """The bundle's onnxruntime session; at call ``fail_at`` it makes onnxruntime itself raise (an
    input name the graph does not have) or, with ``stall_s``, blocks that long (wall clock)."""

    def __init__(self, inner, clock, fail_at: int, stall_s: float | None = None):
        self.inner, self.clock, self.fail_at, self.stall_s = inner, clock, fail_at, stall_s
        self.calls, self.failed_at = 0, None

    def run(self, outputs, feeds):
        self.calls += 1
        if self.calls == self.fail_at:
            self.failed_at = self.clock()
            if self.stall_s is None:
                return self.inner.run(outputs, {"no_such_input": next(iter(feeds.values()))})
            time.sleep(self.stall_s)
        return self.inner.run(outputs, feeds)


class CommandLog:
    """Passes commands on, keeping (backend time, q, all-kp-zero) of each."""

    def __init__(self, inner):
        self.inner, self.commands = inner, []

    def __getattr__(self, name):
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def send(self, cmd: MotorCommand) -> None:
        t = self.inner.now()  # before: a lockstep DDS clock advances with each command
        self.inner.send(cmd)
        self.commands.append((t, cmd.q.copy(), not np.any(cmd.kp)))

    def first_damping(self, after: float = -np.inf) -> float | None:
        return next((t for t, _, damp in self.commands if damp and t >= after - 1e-9), None)


@dataclass(frozen=True)
class Case:
    id: str
    expect: str
    """The fault kind of the first safety event."""
    state: tuple[str, dict] | None = None
    """A state corruption ``(kind, params)``: FaultInjector kinds (``freeze`` is ``freeze_tick``
    there)."""
    on_wire: bool = True
    """Over DDS the simulator corrupts LowState itself (else a FaultInjector around the backend)."""
    policy: str | None = None
    """``raise``: onnxruntime raises; ``stall``: the policy blocks (the watchdog's case)."""
    raises: type | None = None
    """What ``run()`` re-raises (backend failures)."""
    at: float = FAULT_AT
    delay: float = 0.0
    """From the first corrupted state to detectable, s (the stale timeout for a frozen tick)."""
    cfg: dict = field(default_factory=dict)


Q_BAD = np.zeros(28)
CASES = [
    Case("frozen_tick", "stale_state", ("freeze", {}), delay=SAFETY.stale_timeout_s),
    Case("tick_backwards", "tick_backwards", ("tick_jump", {"by": -5000})),
    Case("tick_future", "tick_future", ("tick_jump", {"by": 5000})),
    Case("quat_zero", "bad_quaternion", ("value", {"field": "imu_quat", "value": np.zeros(4)})),
    Case(
        "quat_1e-300",
        "bad_quaternion",
        ("value", {"field": "imu_quat", "value": np.array([1e-300, 0.0, 0.0, 0.0])}),
    ),
    Case(
        "quat_not_unit",
        "bad_quaternion",
        ("value", {"field": "imu_quat", "value": np.array([0.9, 0.0, 0.0, 0.0])}),
    ),
    Case("nan_joint", "non_finite", ("nan", {"field": "joint_pos", "index": 5})),
    Case(
        "joint_limit",
        "joint_limit",
        ("value", {"field": "joint_pos", "value": g1.DEFAULT_JOINT_POS + 3.0}),
    ),
    Case(
        "torque",
        "torque",
        ("value", {"field": "joint_torque", "value": 2.0 * g1.EFFORT_LIMIT}),
    ),
    Case(
        "stuck_encoders_in_stand_up",
        "stuck_encoder",
        ("stuck", {"joints": None}),
        at=0.0,
        cfg={"stand_up_s": 0.5, "start_frame": STUCK_FRAME},
    ),
    Case("joints_28", "bad_state", ("value", {"field": "joint_pos", "value": Q_BAD}), False),
    Case(
        "joints_1x29",
        "bad_state",
        ("value", {"field": "joint_pos", "value": g1.DEFAULT_JOINT_POS[None].copy()}),
        False,
    ),
    Case(
        "joints_object_dtype",
        "bad_state",
        ("value", {"field": "joint_pos", "value": g1.DEFAULT_JOINT_POS.astype(object)}),
        False,
    ),
    Case("stamp_future", "future_stamp", ("stamp_ahead", {"by": 1.0}), False),
    Case("backend_raises", "backend", ("raise", {}), False, raises=InjectedFault),
    Case("send_raises", "backend", ("send_raise", {}), False, raises=InjectedFault),
    Case("onnx_raises", "policy", policy="raise"),
    Case(
        "policy_stalls",
        "watchdog",
        policy="stall",
        cfg={"watchdog_s": 0.3, "watchdog_sim_clock": True},
    ),
]


def _controller(bundle, backend, case: Case) -> tuple[G1Controller, FlakySession | None]:
    flaky = None
    if case.policy is not None:
        steps_before = int(round((case.at - 0.2) * COMMAND_HZ))  # policy steps before the fault
        flaky = FlakySession(
            bundle.session,
            backend.now,
            steps_before + 1,
            stall_s=1.0 if case.policy == "stall" else None,
        )
        bundle = replace(bundle, session=flaky)
    cfg = ControllerCfg(
        **{"stand_up_s": 0.2, "command_hz": COMMAND_HZ, "safety": SafetyCfg(), **case.cfg}
    )
    return G1Controller(bundle, backend, cfg=cfg), flaky


def _drive(ctl: G1Controller, injector: FaultInjector, case: Case) -> None:
    """Start, inject at ``case.at`` (backend-side faults), run on until damped."""
    t0 = injector.now()
    if case.state is not None and not (case.on_wire and injector.wire):
        kind, params = case.state
        injector.inject("freeze_tick" if kind == "freeze" else kind, t0 + case.at, **params)
    ctl.start()
    if case.raises is not None:
        with pytest.raises(case.raises):
            ctl.run(case.at + 0.3, start=False)
    else:
        ctl.run(case.at + 0.3, start=False)


def _detectable(case: Case, seen: float, log: CommandLog, ctl: G1Controller) -> float:
    """When the fault became detectable, s: its first sight plus the check's own delay; for the
    stuck encoders, the first tick at least ``stuck_encoder_s`` after it whose previous command had
    moved more than ``stuck_encoder_rad`` from the first one."""
    if case.expect != "stuck_encoder":
        return seen + case.delay
    times = np.array([t for t, _, _ in log.commands])
    q = np.array([c for _, c, _ in log.commands])
    moved = np.max(np.abs(q - q[0]), axis=1) > SAFETY.stuck_encoder_rad
    t_motion = times[np.argmax(moved)]
    return max(seen + SAFETY.stuck_encoder_s, t_motion + ctl.command_dt)


def _check(case: Case, ctl: G1Controller, seen: float, damped: float | None, log: CommandLog):
    assert ctl.events, f"{case.id}: no safety event; {ctl.summary()}"
    event = ctl.events[0]
    assert event.kind == case.expect, (case.id, event)
    assert ctl.mode == Mode.DAMPING, case.id
    assert ctl.transitions[-1].target == Mode.DAMPING
    detectable = _detectable(case, seen, log, ctl)
    # damped in the tick that saw it (a stalled policy: the watchdog damps at the stalled tick)
    assert damped is not None and damped == pytest.approx(event.time, abs=1e-6), (case.id, event)
    assert -1e-9 <= event.time - detectable <= PERIOD + 1e-9, (case.id, event, detectable)


# ---------------------------------------------------------------- in process
@pytest.fixture(scope="module")
def clip():
    return sway_clip(4.0)


@pytest.fixture(scope="module")
def bundle(clip, tmp_path_factory):
    return load_bundle(
        export_reference_replay(clip, tmp_path_factory.mktemp("faults") / "replay", clip_id="sway")
    )


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_fault_damps_within_one_period_in_process(bundle, clip, case):
    sim = MujocoSim(STIFF)
    sim.reset(qpos_from_clip(clip)[0])
    log = CommandLog(LockstepBackend(sim))
    injector = FaultInjector(log)
    injector.wire = False
    ctl, flaky = _controller(bundle, injector, case)
    _drive(ctl, injector, case)
    seen = flaky.failed_at if flaky is not None else injector.fault_seen_at
    assert seen is not None, case.id
    _check(case, ctl, seen, log.first_damping(after=seen), log)
    if case.policy == "stall":  # the watchdog damped while the loop stood still
        assert ctl.watchdog_trips == 1 and ctl.watchdog_commands >= 1
    # the motors now run damping
    assert np.all(sim._pending[-1][1].kp == 0) if sim._pending else np.all(sim._active.kp == 0)


def test_tilt_is_never_nan_and_broken_quaternions_read_as_fallen():
    for quat in (np.zeros(4), np.array([1e-300, 0, 0, 0]), np.array([np.nan, 0, 0, 1])):
        assert tilt_angle(quat) == pytest.approx(np.pi)
    assert tilt_angle(np.array([2.0, 0, 0, 0])) == pytest.approx(0.0)  # normalised


def test_no_fault_without_injection_in_process(bundle, clip):
    """The checks stay quiet on a healthy run (stand-up with motion, then the replay)."""
    sim = MujocoSim(STIFF)
    sim.reset(qpos_from_clip(clip)[0])
    cfg = ControllerCfg(stand_up_s=0.5, start_frame=STUCK_FRAME, command_hz=500.0)
    ctl = G1Controller(bundle, LockstepBackend(sim), cfg=cfg)
    summary = ctl.run(2.0)
    assert summary["final_state"] == "run" and summary["safety_events"] == []


# ---------------------------------------------------------------- over DDS
@pytest.fixture(scope="module")
def dds_results(bundle, clip):
    """One simulator process for all the cases: after each, a motors-off command puts the robot
    back in its start pose and starts the next episode (with its wire fault, if any)."""
    pytest.importorskip("unitree_sdk2py")
    from meshmimic_envs.deploy.backends import unitree_sdk2 as sdk2
    from meshmimic_envs.deploy.backends.dds_sim import DdsSimCfg, StateFault, start_simulator

    faults = tuple(
        StateFault(kind=c.state[0], at_s=c.at, params=c.state[1])
        if c.state is not None and c.on_wire
        else None
        for c in CASES
    )
    sim_cfg = DdsSimCfg(
        domain_id=DDS_DOMAIN,
        sim=STIFF,
        sync="lockstep",
        lockstep_command_hz=COMMAND_HZ,
        faults=faults,
        reset_on_motors_off=True,
    )
    proc = start_simulator(sim_cfg, qpos_from_clip(clip)[0])
    backend = sdk2.LockstepSdk2Backend("lo", sim_cfg.domain_id, command_hz=COMMAND_HZ)
    results = {}
    try:
        backend.wait_for_state(30.0)
        for case in CASES:
            log = CommandLog(backend)
            injector = FaultInjector(log)
            injector.wire = True
            ctl, flaky = _controller(bundle, injector, case)
            t_start = backend.now()
            _drive(ctl, injector, case)
            results[case.id] = (ctl, flaky, injector, log, t_start)
            # motors off: the simulator resets the robot and starts the next episode
            backend.reset_simulator()
    finally:
        backend.close()
        record = proc.stop()
    return results, record


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_fault_damps_within_one_period_over_dds(dds_results, clip, case):
    results, record = dds_results
    assert "error" not in record, record
    ctl, flaky, injector, log, t_start = results[case.id]
    episode = record["episodes"][CASES.index(case)]
    if flaky is not None:
        seen = flaky.failed_at
    elif case.on_wire:
        seen = episode["fault_at_s"]
        assert seen == pytest.approx(episode["start_s"] + case.at, abs=PERIOD + 1e-6)
    else:
        seen = injector.fault_seen_at
    assert seen is not None, (case.id, episode)
    # the simulator's own record: the first damping command it received, in simulated time
    _check(case, ctl, seen, episode["first_damping_s"], log)
    assert record["bad_crc"] == 0 and record["bad_mode_machine"] == 0
    # the stand-up started from the reset pose, not from a state of the episode before (a state
    # re-published by the simulator before it took the reset, under load, once did)
    if ctl._stand is not None:
        np.testing.assert_allclose(ctl._stand[1], qpos_from_clip(clip)[0][7:], atol=1e-6)
