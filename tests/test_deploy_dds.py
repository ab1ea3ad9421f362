"""Deploy over DDS: the real-robot code path (Unitree SDK2 LowCmd/LowState on loopback, on a DDS
domain of this test process's own) against the sim2sim simulator in its own process. One run
serves all tests here: a reference-replay bundle keeps the robot up for 10 s of simulated time,
then the simulator stops publishing LowState (lost DDS messages) and the controller must damp.

The simulator runs in lockstep (each command advances physics by one command period) and the
controller, through ``LockstepSdk2Backend``, runs on the simulator's clock and waits for the state
of each command: the runs are the same on an idle and on a loaded machine (before, a controller on
the wall clock read a state one or more periods old whenever the simulator process was delayed,
and the trained Walk1 policy fell on a loaded machine). Commands go at 50 Hz: Python's DDS
serialisation costs 0.25-1 ms a message (see docs/deploy.md).
"""

import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("unitree_sdk2py")

from test_deploy import DDS_DOMAIN, STIFF, sway_clip  # noqa: E402

from meshmimic_envs.clips import qpos_from_clip  # noqa: E402
from meshmimic_envs.deploy.backends import unitree_sdk2 as sdk2  # noqa: E402
from meshmimic_envs.deploy.backends.dds_sim import SIM_MODE_MACHINE, DdsSimCfg, start_simulator  # noqa: E402
from meshmimic_envs.deploy.backends.mujoco_sim import MotorCommand, SimCfg  # noqa: E402
from meshmimic_envs.deploy.bundle import load_bundle  # noqa: E402
from meshmimic_envs.deploy.controller import ControllerCfg, G1Controller, Mode  # noqa: E402
from meshmimic_envs.deploy.export import export_reference_replay  # noqa: E402
from meshmimic_envs.deploy.safety import TICK_S, SafetyCfg  # noqa: E402
from meshmimic_envs.robots import g1  # noqa: E402

COMMAND_HZ = 50.0
STALE_S = SafetyCfg().stale_timeout_s  # the default: the controller runs on simulated time
UP_S = 10.0
STAND_UP_S = 0.5
DROP_AT = STAND_UP_S + UP_S + 0.3  # sim time at which LowState stops


@pytest.fixture(scope="module")
def dds_run(tmp_path_factory):
    clip = sway_clip(12.0)
    bundle = load_bundle(
        export_reference_replay(clip, tmp_path_factory.mktemp("dds") / "replay", clip_id="sway")
    )
    sim_cfg = DdsSimCfg(
        domain_id=DDS_DOMAIN,
        sim=SimCfg(kp_scale=STIFF.kp_scale, kd_scale=STIFF.kd_scale),
        sync="lockstep",
        lockstep_command_hz=COMMAND_HZ,
        drop_state_after_s=DROP_AT,
    )
    proc = start_simulator(sim_cfg, qpos_from_clip(clip)[0])
    backend = sdk2.LockstepSdk2Backend("lo", sim_cfg.domain_id, command_hz=COMMAND_HZ)
    try:
        backend.wait_for_state(30.0)
        assert backend.mode_machine == SIM_MODE_MACHINE
        ctl = G1Controller(
            bundle,
            backend,
            cfg=ControllerCfg(
                stand_up_s=STAND_UP_S,
                command_hz=COMMAND_HZ,
                safety=SafetyCfg(stale_timeout_s=STALE_S),
            ),
        )
        ctl.start()
        # run until the robot has been in `run` for UP_S s of sim time (LowState.tick * 2 ms)
        up_summary = up_state = None
        give_up = time.monotonic() + 120.0
        while ctl.mode in (Mode.STAND_UP, Mode.RUN) and time.monotonic() < give_up:
            ctl.run(0.25, start=False)
            state = backend.latest_state()
            if up_summary is None and state.tick * TICK_S >= STAND_UP_S + UP_S:
                up_summary, up_state = ctl.summary(), state
        last_state = backend.latest_state()
        ctl.run(0.2, start=False)
        # a command with a corrupted CRC must be dropped by the simulated robot
        bad = sdk2.fill_lowcmd(
            sdk2.sdk().new_lowcmd(),
            MotorCommand.damping(g1.DEFAULT_JOINT_POS, g1.KD),
            backend.mode_machine,
        )
        bad.crc ^= 1
        backend._pub.Write(bad)
        time.sleep(0.3)
    finally:
        backend.close()
        record = proc.stop()
    return {
        "up": up_summary,
        "up_state": up_state,
        "ctl": ctl,
        "record": record,
        "last_state": last_state,
        "backend": backend,
    }


@pytest.mark.slow
def test_sim2sim_over_dds_replay_keeps_robot_up_for_10s(dds_run):
    up, record = dds_run["up"], dds_run["record"]
    assert "error" not in record, record
    assert up is not None, "the simulated robot never reached 10 s of run time"
    assert up["final_state"] == "run" and up["falls"] == 0 and up["safety_events"] == []
    # motion capture over DDS: the torso is still up after 10 s
    assert dds_run["up_state"].torso_pos_w[2] > 0.7
    # the simulator's own record: no fall before the drop (damping lets the robot sag afterwards)
    assert record["fell_at_s"] is None or record["fell_at_s"] > DROP_AT
    assert record["sim_time_s"] >= STAND_UP_S + UP_S
    # every command carried a valid CRC and the state's mode_machine (else the robot would drop it)
    assert record["bad_mode_machine"] == 0
    assert record["commands"] >= (STAND_UP_S + UP_S) * COMMAND_HZ
    assert record["bad_crc"] == 1  # only the corrupted one


@pytest.mark.slow
def test_lost_dds_messages_put_controller_in_damping(dds_run):
    ctl, last, record = dds_run["ctl"], dds_run["last_state"], dds_run["record"]
    assert ctl.mode == Mode.DAMPING
    event = ctl.events[0]
    assert event.kind == "stale_state"
    # the last LowState before the drop (lockstep publishes after each batch of received commands)
    assert DROP_AT - 1.0 / COMMAND_HZ - 1e-9 <= last.tick * TICK_S < DROP_AT
    # damped at the first tick after the stale deadline, on simulated time: within one period
    lag = event.time - (last.stamp + STALE_S)
    assert 0.0 < lag <= 1.0 / COMMAND_HZ + 1e-9
    assert record["episodes"][0]["first_damping_s"] == pytest.approx(event.time, abs=1e-6)
    assert np.isfinite(ctl.summary()["time_up_s"])


def test_reset_lets_no_pre_reset_state_into_the_next_episode():
    """A simulator slow to carry out a reset (``reset_delay_s``) keeps re-publishing the pre-reset
    state, as a loaded one's idle loop did when the over-DDS fault tests failed under load: that
    state has the time the reset is expected at, so a wait for the time alone took it for the reset
    state and the next episode's stand-up started from the old pose (26 rad/s at the knee one tick
    later). The episode number on the wire keeps it out; a resent reset is carried out once."""
    sim_cfg = DdsSimCfg(
        domain_id=DDS_DOMAIN,
        sim=STIFF,
        sync="lockstep",
        lockstep_command_hz=COMMAND_HZ,
        reset_on_motors_off=True,
        reset_delay_s=0.5,
    )
    q_start = g1.default_qpos()
    proc = start_simulator(sim_cfg, q_start)
    backend = sdk2.LockstepSdk2Backend("lo", sim_cfg.domain_id, command_hz=COMMAND_HZ)
    z = np.zeros(len(g1.JOINT_NAMES))
    try:
        start = backend.wait_for_state(30.0)
        q0 = start.joint_pos.copy()
        np.testing.assert_allclose(q0, q_start[7:], atol=1e-6)
        target = q0 + 0.3  # every joint 0.3 rad off its start pose
        for _ in range(10):
            backend.send(MotorCommand(q=target, dq=z, kp=g1.KP, kd=g1.KD, tau=z))
            backend.sleep_until(backend.now())
        moved = backend.latest_state()
        assert np.max(np.abs(moved.joint_pos - q0)) > 0.05
        t = backend.now()
        backend.wait_s = 0.15  # shorter than the simulator's delay: the reset is resent
        backend.reset_simulator()
        st = backend.latest_state()
        assert st.tick == round(t / TICK_S)  # the simulator's clock goes on
        np.testing.assert_allclose(st.joint_pos, q0, atol=1e-6)  # the start pose, not `moved`
        np.testing.assert_allclose(st.torso_pos_w, start.torso_pos_w, atol=1e-6)
        assert backend.stale_messages >= 2  # the re-published pre-reset states, dropped
        assert backend.reset_resends >= 1 and backend.sync_losses == 0
        # the next episode's first command steps the reset robot
        backend.send(MotorCommand(q=q0, dq=z, kp=g1.KP, kd=g1.KD, tau=z))
        backend.sleep_until(backend.now())
        assert backend.latest_state().tick == round(t / TICK_S) + round(1000 / COMMAND_HZ)
    finally:
        backend.close()
        record = proc.stop()
    assert "error" not in record, record
    assert [e["commands"] for e in record["episodes"]] == [10, 1]
    assert record["reset_repeats"] == backend.reset_resends  # each resend answered, not obeyed
    assert record["stale_commands"] == 0


def test_lockstep_stamps_a_re_published_state_with_the_time_it_was_sent():
    """While a (slow: ``command_delay_s``) simulator has not yet stepped the newest command it keeps
    re-publishing the state before it. Such a state is one period old; stamped with the clock on
    arrival it read as fresh and shared its stamp with the next state, which the tick checks then
    skipped (over DDS under load the ``tick_backwards`` fault was reported as ``tick_future``)."""
    sim_cfg = DdsSimCfg(
        domain_id=DDS_DOMAIN,
        sim=STIFF,
        sync="lockstep",
        lockstep_command_hz=COMMAND_HZ,
        command_delay_s=0.6,
    )
    proc = start_simulator(sim_cfg, g1.default_qpos())
    backend = sdk2.LockstepSdk2Backend("lo", sim_cfg.domain_id, command_hz=COMMAND_HZ)
    z = np.zeros(len(g1.JOINT_NAMES))
    cmd = MotorCommand(q=g1.DEFAULT_JOINT_POS, dq=z, kp=g1.KP, kd=g1.KD, tau=z)
    try:
        backend.wait_for_state(30.0)
        backend.send(cmd)
        backend.sleep_until(backend.now())
        t1, n = backend.now(), backend.states_received
        assert backend.latest_state().stamp == pytest.approx(t1, abs=1e-9)
        backend.send(cmd)  # the simulator holds it 0.6 s, re-publishing the state of t1
        t2 = backend.now()
        give_up = time.monotonic() + 10.0
        while backend.states_received < n + 2 and time.monotonic() < give_up:
            time.sleep(0.01)
        again = backend.latest_state()
        assert again.tick == round(t1 / TICK_S)  # a re-published state of t1 ...
        assert again.stamp == pytest.approx(t1, abs=1e-9)  # ... one period old, not t2
        backend.sleep_until(t2)
        new = backend.latest_state()
        assert new.tick == round(t2 / TICK_S) and new.stamp == pytest.approx(t2, abs=1e-9)
        assert backend.sync_losses == 0
    finally:
        backend.close()
        record = proc.stop()
    assert "error" not in record, record


def test_lost_dds_messages_damp_with_simulator_in_process(tmp_path):
    """The same fault, quickly: the simulator serves from a thread of this process."""
    import threading

    from meshmimic_envs.deploy.backends.dds_sim import DdsSimulator

    clip = sway_clip(3.0)
    bundle = load_bundle(export_reference_replay(clip, tmp_path / "replay", clip_id="sway"))
    cfg = DdsSimCfg(
        domain_id=DDS_DOMAIN,
        sim=SimCfg(kp_scale=STIFF.kp_scale, kd_scale=STIFF.kd_scale),
        sync="lockstep",
        lockstep_command_hz=COMMAND_HZ,
        drop_state_after_s=1.0,
    )
    sim = DdsSimulator(cfg, qpos_from_clip(clip)[0])
    stop, out = threading.Event(), {}
    thread = threading.Thread(target=lambda: out.update(sim.serve(stop)), daemon=True)
    thread.start()
    backend = sdk2.LockstepSdk2Backend("lo", cfg.domain_id, command_hz=COMMAND_HZ)
    try:
        backend.wait_for_state(10.0)
        ctl = G1Controller(
            bundle,
            backend,
            cfg=ControllerCfg(
                stand_up_s=0.2, command_hz=COMMAND_HZ, safety=SafetyCfg(stale_timeout_s=STALE_S)
            ),
        )
        ctl.start()
        give_up = time.monotonic() + 30.0
        while ctl.mode in (Mode.STAND_UP, Mode.RUN) and time.monotonic() < give_up:
            ctl.run(0.2, start=False)
        last = backend.latest_state()
    finally:
        backend.close()
        stop.set()
        thread.join(10.0)
    assert ctl.mode == Mode.DAMPING and ctl.events[0].kind == "stale_state"
    assert [t.target for t in ctl.transitions] == [Mode.STAND_UP, Mode.RUN, Mode.DAMPING]
    assert 0.7 <= last.tick * TICK_S < 1.0
    lag = ctl.events[0].time - (last.stamp + STALE_S)
    assert 0.0 < lag <= 1.0 / COMMAND_HZ + 1e-9
    assert out["episodes"][0]["first_damping_s"] == pytest.approx(ctl.events[0].time, abs=1e-6)
    assert out["bad_crc"] == 0 and out["bad_mode_machine"] == 0 and out["commands"] > 0


@pytest.mark.slow
def test_cli_deploy_sim2sim_prints_summary(tmp_path):
    import json
    import os
    import subprocess
    import sys

    clip = sway_clip(4.0)
    export_reference_replay(clip, tmp_path / "replay", clip_id="sway")
    cmd = [
        sys.executable,
        "-m",
        "meshmimic_envs.cli",
        "deploy",
        "--bundle",
        str(tmp_path / "replay"),
        "--backend",
        "sim2sim",
        "--duration",
        "2",
        "--sync",
        "lockstep",
        "--command-hz",
        "50",
        "--stale-timeout",
        "0.3",
        "--domain",
        str(DDS_DOMAIN + 1),
        "--sim-kp-scale",
        "8",
        "--sim-kd-scale",
        "2",
        "--stand-up",
        "0.3",
        "--summary",
        str(tmp_path / "summary.json"),
    ]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"}
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    assert summary == json.loads((tmp_path / "summary.json").read_text())
    assert (
        summary["final_state"] == "run" and summary["falls"] == 0 and summary["safety_events"] == []
    )
    assert summary["time_up_s"] > 1.5 and not summary["sim"]["fallen"]
    assert summary["dds"]["domain"] == DDS_DOMAIN + 1 and summary["sim"]["bad_crc"] == 0
    assert "state idle -> stand_up" in proc.stderr and "state stand_up -> run" in proc.stderr


WALK1_BUNDLE = Path(__file__).resolve().parents[1] / "assets" / "policies" / "walk1-nostateest"
WALK1_START = 50
"""Where the Walk1 run starts, 1 s into the clip (see the bundle's README); 10 s later it is at
frame 550, short of the clip's end (600)."""


def test_trained_walk1_policy_walks_10s_over_dds():
    """The committed Walk1 policy (residual actions, no state estimation) on the sim2sim simulator
    in its own process, over DDS, with the simulator's own physics (torque PD at 500 Hz, 4 ms motor
    delay, foot friction 0.8): up for 10 s of walking, no fall, no safety event."""
    from meshmimic_envs.clips.kinematics import qvel_from_clip
    from meshmimic_envs.deploy.observation import clip_at_rate
    from meshmimic_envs.scenes import load_scene

    bundle = load_bundle(WALK1_BUNDLE)
    assert bundle.metadata.clip_id == "Walk1" and not bundle.metadata.state_estimation
    clip = clip_at_rate(load_scene("Walk1").clip, bundle.metadata.control_hz)
    sim_cfg = DdsSimCfg(
        domain_id=DDS_DOMAIN, sim=SimCfg(), sync="lockstep", lockstep_command_hz=COMMAND_HZ
    )
    assert (sim_cfg.sim.motor_delay_s, sim_cfg.sim.foot_friction) == (0.004, 0.8)
    proc = start_simulator(
        sim_cfg,
        qpos_from_clip(clip)[WALK1_START],
        scene="Walk1",
        qvel0=qvel_from_clip(clip)[WALK1_START],
    )
    backend = sdk2.LockstepSdk2Backend("lo", sim_cfg.domain_id, command_hz=COMMAND_HZ, mocap=False)
    try:
        backend.wait_for_state(30.0)
        ctl = G1Controller(
            bundle,
            backend,
            cfg=ControllerCfg(
                stand_up_s=0.0,
                command_hz=COMMAND_HZ,
                start_frame=WALK1_START,
                safety=SafetyCfg(stale_timeout_s=STALE_S),
            ),
        )
        ctl.start()
        summary, give_up = None, time.monotonic() + 120.0
        while ctl.mode in (Mode.STAND_UP, Mode.RUN) and time.monotonic() < give_up:
            ctl.run(0.25, start=False)
            if backend.latest_state().tick * TICK_S >= UP_S:
                summary = ctl.summary()
                break
    finally:
        backend.close()
        record = proc.stop()
    assert "error" not in record, record
    assert summary is not None, f"down before 10 s: {ctl.summary()}"
    assert summary["final_state"] == "run" and summary["falls"] == 0
    assert summary["safety_events"] == [] and summary["reference_frame"] >= WALK1_START + 490
    assert record["fell_at_s"] is None and record["sim_time_s"] >= UP_S
    assert record["min_torso_height"] > 0.6
    assert record["bad_crc"] == 0 and record["bad_mode_machine"] == 0


@pytest.mark.slow
def test_cli_deploy_walk1_bundle_runs_the_policy_with_its_defaults(tmp_path):
    """The new user's command (issue 19.5): a 2 s run of the committed bundle with no other flag
    walks (lockstep, the bundle's deploy.json) instead of spending the run standing up."""
    import json
    import os
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "meshmimic_envs.cli", "deploy", "--bundle", str(WALK1_BUNDLE)]
    cmd += ["--backend", "sim2sim", "--duration", "2", "--domain", str(DDS_DOMAIN + 2)]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"}
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    assert summary["final_state"] == "run" and summary["safety_events"] == []
    assert summary["policy_steps"] >= 99 and summary["time_up_s"] >= 1.98
    assert summary["flags"]["sync"] == "lockstep" and summary["flags"]["start_frame"] == 50
    assert summary["dds"]["lockstep_sync_losses"] == 0
    assert "deploy flags not given" in proc.stderr and "deploy.json" in proc.stderr
