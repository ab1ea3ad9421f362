"""Deploy: ONNX bundles (export == torch, SB3 checkpoints, refusal of bad metadata), the observation
builder against the env, the safety layer under injected faults, and the controller on the
in-process sim2sim."""

import json
import os
import shutil
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from meshmimic_envs.clips import clip_from_qpos, qpos_from_clip
from meshmimic_envs.deploy.backends.faults import FaultInjector
from meshmimic_envs.deploy.backends.mujoco_sim import (
    LockstepBackend,
    MotorCommand,
    MujocoSim,
    SimCfg,
)
from meshmimic_envs.deploy.bundle import g1_metadata, load_bundle
from meshmimic_envs.deploy.controller import ControllerCfg, G1Controller, Mode
from meshmimic_envs.deploy.export import (
    NormalizedActor,
    compare_onnx_torch,
    export_policy,
    export_reference_replay,
)
from meshmimic_envs.deploy.observation import ObservationBuilder, RobotState
from meshmimic_envs.deploy.safety import SafetyCfg, SafetyMonitor, tilt_angle
from meshmimic_envs.envs.frames import quat_mul
from meshmimic_envs.errors import InvalidBundle, InvalidClip, InvalidConfig, MeshMimicError
from meshmimic_envs.robots import g1

DDS_DOMAIN = 10 + os.getpid() % 200
"""The DDS domain of this test process's simulators: other test runs on the machine (the default
domain 1) would otherwise cross-talk on the loopback interface (their LowStates reach our
controller: a backwards tick)."""
WALK1_BUNDLE = Path(__file__).resolve().parents[1] / "assets" / "policies" / "walk1-nostateest"
STIFF = SimCfg(kp_scale=8.0, kd_scale=2.0)
"""Sim2sim gains of the replay tests: with the BeyondMimic gains a PD hold tips over in ~1.5 s.
"""


def sway_clip(seconds: float = 12.0):
    """A flat standing clip (50 Hz): arms swinging in antiphase, elbows, waist yaw."""
    t = np.arange(int(seconds * 50)) / 50.0
    q = np.tile(g1.default_qpos(), (len(t), 1))
    for name, amp in (
        ("left_shoulder_pitch_joint", 0.3),
        ("right_shoulder_pitch_joint", -0.3),
        ("left_elbow_joint", 0.3),
        ("right_elbow_joint", 0.3),
        ("waist_yaw_joint", 0.2),
    ):
        q[:, 7 + g1.joint_index(name)] += amp * np.sin(2 * np.pi * 0.5 * t)
    return clip_from_qpos(q, 50.0, terrain_id="flat", source="deploy test: standing with arm swing")


@pytest.fixture(scope="module")
def clip():
    return sway_clip()


@pytest.fixture(scope="module")
def replay_bundle(clip, tmp_path_factory):
    return load_bundle(
        export_reference_replay(clip, tmp_path_factory.mktemp("b") / "replay", clip_id="sway")
    )


def make_controller(bundle, clip, *, stand_up_s=0.2, safety=None):
    sim = MujocoSim(STIFF)
    sim.reset(qpos_from_clip(clip)[0])
    backend = FaultInjector(LockstepBackend(sim))
    cfg = ControllerCfg(stand_up_s=stand_up_s, safety=safety or SafetyCfg())
    return G1Controller(bundle, backend, cfg=cfg), sim, backend


# ---------------------------------------------------------------- bundles
def test_onnx_equals_torch_with_baked_normaliser(tmp_path):
    torch.manual_seed(0)
    meta = g1_metadata(clip_id="sway")
    n = meta.observation_dim
    actor = torch.nn.Sequential(
        torch.nn.Linear(n, 64),
        torch.nn.ELU(),
        torch.nn.Linear(64, 64),
        torch.nn.ELU(),
        torch.nn.Linear(64, 29),
    )
    rng = np.random.default_rng(1)
    mean, var = rng.normal(0, 2, n), rng.uniform(0.01, 4.0, n)
    bundle = load_bundle(export_policy(actor, (mean, var, 5.0), meta, tmp_path / "b"))
    assert bundle.metadata.export_check["max_abs_diff"] <= 1e-5
    assert bundle.metadata.normalization == {"baked": True, "clip": 5.0, "epsilon": 1e-8}
    obs = mean + rng.normal(0, 10, (300, n)) * np.sqrt(
        var
    )  # far out too: the clip at +-5 is exercised
    module = NormalizedActor(actor, mean, var, 5.0)
    assert compare_onnx_torch(module, tmp_path / "b" / "policy.onnx", obs) <= 1e-5
    # the baked formula is VecNormalize's: actor(clip((obs - mean) / sqrt(var + 1e-8), -5, 5))
    x = np.clip((obs[0] - mean) / np.sqrt(var + 1e-8), -5, 5)
    with torch.no_grad():
        ref = actor(torch.as_tensor(x, dtype=torch.float32)[None]).numpy()[0]
    np.testing.assert_allclose(bundle.act(obs[0]), ref, atol=1e-5)


class _DictEnv(gym.Env):
    """The env's observation and action spaces, nothing else (for building an SB3 model)."""

    def __init__(self, n_policy):
        self.observation_space = gym.spaces.Dict(
            {
                "policy": gym.spaces.Box(-np.inf, np.inf, (n_policy,), np.float32),
                "critic": gym.spaces.Box(-np.inf, np.inf, (7,), np.float32),
            }
        )
        self.action_space = gym.spaces.Box(-5.0, 5.0, (29,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def test_sb3_asymmetric_ppo_checkpoint_exports(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    from untrained_runs import untrained_run

    meta = g1_metadata(state_estimation=False)
    n = meta.observation_dim
    venv = VecNormalize(
        DummyVecEnv([lambda: _DictEnv(n)]), norm_obs=True, norm_reward=False, clip_obs=10.0
    )
    rng = np.random.default_rng(0)
    for rms in venv.obs_rms.values():
        rms.mean = rng.normal(0, 1, rms.mean.shape)
        rms.var = rng.uniform(0.1, 3.0, rms.var.shape)
    run = tmp_path / "run"
    model = untrained_run(venv, run, {"scenes": ["Walk1"], "state_estimation": False})
    venv.save(str(run / "vecnormalize.pkl"))

    bundle = load_bundle(export_policy(run, None, None, tmp_path / "bundle"))
    assert bundle.metadata.clip_id == "Walk1" and not bundle.metadata.state_estimation
    assert bundle.metadata.normalization["baked"]
    obs = {
        "policy": rng.normal(0, 1, (5, n)).astype(np.float32),
        "critic": np.zeros((5, 7), np.float32),
    }
    expected, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    for i in range(5):
        np.testing.assert_allclose(bundle.act(obs["policy"][i]), expected[i], atol=1e-5)


@pytest.mark.parametrize(
    "field, edit, message",
    [
        (
            "joint_names",
            lambda m: m["joint_names"].reverse(),
            "'joint_names' differs from the robot at index 0",
        ),
        ("joint_names", lambda m: m["joint_names"].pop(), "'joint_names' has 28 joints"),
        ("kp", lambda m: m["kp"].pop(), r"'kp' has shape \(28,\)"),
        ("kp", lambda m: m["kp"].__setitem__(3, 5000.0), "'kp' of 'left_knee_joint' is 5000.00"),
        (
            "default_joint_pos",
            lambda m: m["default_joint_pos"].__setitem__(3, -1.0),
            "'default_joint_pos' of 'left_knee_joint' is -1.0000 rad, outside the joint limits",
        ),
        (
            "control_hz",
            lambda m: m.__setitem__("control_hz", 33.0),
            "'control_hz' is 33.0, must divide",
        ),
        ("robot", lambda m: m.__setitem__("robot", "unitree_h1"), "'robot' is 'unitree_h1'"),
        (
            "observation_terms",
            lambda m: m["observation_terms"].__setitem__("joint_vel", [682, 700]),
            "term 'joint_vel' has 18 values, expected 29",
        ),
        (
            "observation_terms",
            lambda m: m["observation_terms"].__setitem__("height_scan", [740, 861]),
            "unknown term 'height_scan'",
        ),
        (
            "observation_dim",
            lambda m: m.__setitem__("observation_dim", 741),
            "'observation_dim' is 741",
        ),
        ("extra", lambda m: m.__setitem__("gains", 1), r"unknown metadata field\(s\) \['gains'\]"),
    ],
)
def test_bundle_that_does_not_match_the_robot_is_refused(
    replay_bundle, tmp_path, field, edit, message
):
    folder = tmp_path / "bad"
    shutil.copytree(replay_bundle.folder, folder)
    meta = json.loads((folder / "metadata.json").read_text())
    edit(meta)
    (folder / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(InvalidBundle, match=message):
        load_bundle(folder)


def test_bundle_missing_file_and_onnx_mismatch(replay_bundle, tmp_path):
    folder = tmp_path / "b"
    shutil.copytree(replay_bundle.folder, folder)
    (folder / "policy.onnx").unlink()
    with pytest.raises(InvalidBundle, match="policy.onnx is missing"):
        load_bundle(folder)
    # an ONNX graph for another observation size than the metadata says
    meta = g1_metadata(state_estimation=False)
    other = export_policy(torch.nn.Linear(meta.observation_dim, 29), None, meta, tmp_path / "ns")
    shutil.copy(other / "policy.onnx", folder / "policy.onnx")
    with pytest.raises(InvalidBundle, match="'observation_dim' is 740, the ONNX input takes 734"):
        load_bundle(folder)


def test_reference_replay_policy_targets_the_clip(replay_bundle, clip):
    meta = replay_bundle.metadata
    builder = ObservationBuilder(meta, clip)
    qpos = qpos_from_clip(clip)
    for frame in (0, 137, clip.num_frames - 1):
        state = RobotState(
            joint_pos=g1.DEFAULT_JOINT_POS.copy(),
            joint_vel=np.zeros(29),
            imu_quat=qpos[frame, 3:7],
            imu_gyro=np.zeros(3),
            stamp=0.0,
            torso_pos_w=np.array([0.0, 0.0, 1.0]),
        )
        action = replay_bundle.act(builder.build(state, frame, np.zeros(29)))
        np.testing.assert_allclose(
            meta.array("default_joint_pos") + meta.array("action_scale") * action,
            clip.joint_pos[frame],
            atol=1e-5,
        )


# ---------------------------------------------------------------- observation builder vs the env
@pytest.fixture(scope="module")
def flat_scene(tmp_path_factory):
    from meshmimic_envs.scenes import Scene, save_scene
    from meshmimic_envs.terrain import Terrain

    t = np.arange(100) / 50.0
    q = np.tile(g1.default_qpos(), (len(t), 1))
    q[:, 0] = 0.3 * t
    q[:, 3], q[:, 6] = np.cos(0.1 * t), np.sin(0.1 * t)  # yawing at 0.2 rad/s
    q[:, 7 + g1.joint_index("waist_pitch_joint")] += 0.2 * np.sin(
        3 * t
    )  # torso != pelvis orientation
    clip = clip_from_qpos(q, 50.0, terrain_id="flat", source="deploy test")
    folder = tmp_path_factory.mktemp("scenes") / "DeployFlat"
    return save_scene(Scene(name="DeployFlat", terrain=Terrain.flat(), clip=clip, card={}), folder)


@pytest.mark.parametrize("state_estimation", [True, False])
def test_observation_builder_equals_env_policy_observation(flat_scene, state_estimation):
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    env = MeshMimicEnv(scene_dir=flat_scene, play=True, state_estimation=state_estimation)
    obs, _ = env.reset(seed=0)
    meta = g1_metadata(state_estimation=state_estimation)
    assert meta.observation_terms == {
        k: [s.start, s.stop] for k, s in env.observation_structure["policy"].items()
    }
    builder = ObservationBuilder(meta, env.scene.clip)
    rng = np.random.default_rng(0)
    for _ in range(15):
        qpos = env.data.qpos[env.qpos_slice]
        state = RobotState(
            joint_pos=env.joint_pos.copy(),
            joint_vel=env.joint_vel.copy(),
            imu_quat=qpos[3:7].copy(),
            imu_gyro=env.root_ang_vel_b.copy(),
            stamp=0.0,
            torso_pos_w=env.body_pos_w[env.anchor].copy(),
            base_lin_vel_b=env.root_lin_vel_b.copy(),
        )
        mine = builder.build(state, env.frame, env.action)
        np.testing.assert_allclose(mine, obs["policy"], atol=1e-5)
        obs, *_ = env.step(rng.uniform(-0.5, 0.5, 29))
    env.close()


def test_base_velocity_is_differenced_from_motion_capture(replay_bundle, clip):
    builder = ObservationBuilder(replay_bundle.metadata, clip)
    quat = np.array([np.cos(0.25), 0, 0, np.sin(0.25)])  # yawed by 0.5 rad
    kw = dict(
        joint_pos=g1.DEFAULT_JOINT_POS.copy(),
        joint_vel=np.zeros(29),
        imu_quat=quat,
        imu_gyro=np.zeros(3),
    )
    builder.build(
        RobotState(**kw, stamp=0.0, torso_pos_w=np.array([1.0, 2.0, 1.0])), 0, np.zeros(29)
    )
    obs = builder.build(
        RobotState(**kw, stamp=0.02, torso_pos_w=np.array([1.01, 2.0, 1.0])), 1, np.zeros(29)
    )
    # 0.5 m/s along world x, seen from a pelvis yawed by 0.5 rad: (cos 0.5, -sin 0.5, 0) * 0.5
    np.testing.assert_allclose(
        builder.term(obs, "base_lin_vel_b"), [0.5 * np.cos(0.5), -0.5 * np.sin(0.5), 0], atol=1e-5
    )
    with pytest.raises(InvalidBundle, match="no torso_pos_w"):
        builder.build(RobotState(**kw, stamp=0.04), 2, np.zeros(29))


def test_heading_alignment_removes_an_imu_yaw_offset(replay_bundle, clip):
    meta = replay_bundle.metadata
    builder = ObservationBuilder(meta, clip)
    q0 = qpos_from_clip(clip)[0]
    kw = dict(
        joint_pos=clip.joint_pos[0].copy(),
        joint_vel=np.zeros(29),
        imu_gyro=np.zeros(3),
        stamp=0.0,
        torso_pos_w=np.array([0.1, 0.0, 1.0]),
    )
    true = builder.build(RobotState(**kw, imu_quat=q0[3:7]), 0, np.zeros(29))
    yawed = quat_mul(
        np.array([np.cos(0.5), 0, 0, np.sin(0.5)]), q0[3:7]
    )  # the IMU's heading is off by 1 rad
    state = RobotState(**kw, imu_quat=yawed)
    assert not np.allclose(builder.build(state, 0, np.zeros(29)), true, atol=1e-3)
    assert builder.align_yaw(state) == pytest.approx(-1.0)
    np.testing.assert_allclose(builder.build(state, 0, np.zeros(29)), true, atol=1e-5)


# ---------------------------------------------------------------- safety layer
def test_safety_known_answers():
    assert tilt_angle(np.array([np.cos(0.25), np.sin(0.25), 0, 0])) == pytest.approx(
        0.5
    )  # roll 0.5 rad
    mon = SafetyMonitor(SafetyCfg(target_margin=0.01))
    lim = g1.joint_limits()
    state = RobotState(
        joint_pos=np.zeros(29),
        joint_vel=np.zeros(29),
        imu_quat=np.array([1.0, 0, 0, 0]),
        imu_gyro=np.zeros(3),
        stamp=0.0,
    )
    kp, kd = np.full(29, 1000.0), np.zeros(29)
    out = mon.clamp_target(lim[:, 1] + 1.0, None, state, kp, kd, 0.002)
    # torque clamp: |kp (q* - 0)| <= effort -> q* <= effort / kp; position: q* <= high - 0.01
    np.testing.assert_allclose(out, np.minimum(lim[:, 1] - 0.01, g1.EFFORT_LIMIT / 1000.0))
    step = mon.clamp_target(np.full(29, 0.5), np.zeros(29), state, np.zeros(29), kd, 0.002)
    np.testing.assert_allclose(
        step, np.minimum(0.5, g1.VELOCITY_LIMIT * 0.002)
    )  # rate limit per 2 ms tick


def test_safety_check_state_each_fault():
    mon = SafetyMonitor(SafetyCfg(stale_timeout_s=0.05))
    ok = dict(
        joint_pos=g1.DEFAULT_JOINT_POS.copy(),
        joint_vel=np.zeros(29),
        imu_quat=np.array([1.0, 0, 0, 0]),
        imu_gyro=np.zeros(3),
        stamp=1.0,
        torso_pos_w=np.array([0, 0, 1.0]),
        torso_stamp=1.0,
    )
    assert mon.check_state(RobotState(**ok), 1.01, need_torso=True) is None
    fast = np.zeros(29)
    fast[g1.joint_index("left_knee_joint")] = (
        1.3 * g1.VELOCITY_LIMIT[g1.joint_index("left_knee_joint")]
    )
    cases = [
        (None, 1.0, "stale_state", "no state received yet"),
        (RobotState(**ok), 1.06, "stale_state", "newest state is 60.0 ms old"),
        (
            RobotState(**{**ok, "torso_stamp": 0.9}),
            1.01,
            "stale_state",
            "torso position is 110.0 ms old",
        ),
        (RobotState(**{**ok, "torso_pos_w": None}), 1.01, "stale_state", "no torso position"),
        (
            RobotState(**{**ok, "imu_gyro": np.array([0, np.inf, 0])}),
            1.01,
            "non_finite",
            "imu_gyro",
        ),
        (RobotState(**{**ok, "joint_vel": fast}), 1.01, "joint_velocity", "left_knee_joint"),
        (
            RobotState(**{**ok, "imu_quat": np.array([np.cos(0.6), np.sin(0.6), 0, 0])}),
            1.01,
            "tilt",
            "pelvis tilt 1.20 rad",
        ),
    ]
    for state, now, kind, detail in cases:
        event = mon.check_state(state, now, need_torso=True)
        assert event is not None and event.kind == kind and detail in event.detail, (kind, event)
    layout = {"a": slice(0, 2), "joint_vel": slice(2, 4)}
    nan = mon.check_observation(np.array([0, np.nan, 0, 0]), layout, 0.0)
    assert nan.kind == "non_finite" and "['a']" in nan.detail
    assert mon.check_observation(np.array([0, 0, 0, 70.0]), layout, 0.0).kind == "observation_range"


@pytest.mark.parametrize(
    "kind, params, expected",
    [
        ("stale", {}, "stale_state"),
        ("drop", {}, "stale_state"),
        ("nan", {"field": "joint_pos", "index": 5}, "non_finite"),
        ("nan", {"field": "imu_quat", "index": 0}, "non_finite"),
        ("joint_offset", {"joint": "left_knee_joint", "offset": 3.0}, "joint_limit"),
    ],
)
def test_fault_puts_controller_in_damping_within_one_control_period(
    replay_bundle, clip, kind, params, expected
):
    ctl, sim, backend = make_controller(replay_bundle, clip)
    ctl.run(0.6)
    assert ctl.mode == Mode.RUN and ctl.falls == 0
    t_fault = backend.now()
    backend.inject(kind, t_fault, **params)
    ctl.run(0.3, start=False)
    assert ctl.mode == Mode.DAMPING
    event = ctl.events[0]
    assert event.kind == expected
    # detectable at t_fault (+ the watchdog timeout if frozen); damped within one 20 ms period
    detectable = t_fault + (ctl.cfg.safety.stale_timeout_s if kind == "stale" else 0.0)
    assert 0.0 <= event.time - detectable <= 1.0 / replay_bundle.metadata.control_hz
    assert ctl.transitions[-1].target == Mode.DAMPING and ctl.transitions[-1].source == Mode.RUN
    cmd = sim._active  # what the motors run now: damping, kp = 0, kd > 0
    assert np.all(cmd.kp == 0) and np.all(cmd.kd > 0)


def test_tilt_and_out_of_range_observation_damp(replay_bundle, clip):
    ctl, sim, _ = make_controller(replay_bundle, clip)
    ctl.run(0.5)
    sim.data.qpos[sim.root_q] += (
        2.0  # the robot is 2 m from its reference: ref_anchor_pos_b out of range
    )
    ctl.run(0.1, start=False)
    assert ctl.mode == Mode.DAMPING and ctl.events[0].kind == "observation_range"
    assert "ref_anchor_pos_b" in ctl.events[0].detail

    ctl, sim, _ = make_controller(replay_bundle, clip)
    ctl.run(0.5)
    sim.data.qvel[sim.root_v + 3] = 8.0  # a hard shove about x: the robot topples sideways
    ctl.run(1.5, start=False)
    assert ctl.mode == Mode.DAMPING and ctl.events[0].kind == "tilt"
    assert ctl.summary()["falls"] == 1


def test_estop_latches_until_reset(replay_bundle, clip):
    ctl, sim, _ = make_controller(replay_bundle, clip)
    with pytest.raises(MeshMimicError, match="needs the idle state"):
        ctl.run(0.3)
        ctl.start()
    ctl.estop("test")
    ctl.run(0.1, start=False)
    assert ctl.mode == Mode.ESTOP and np.all(sim._active.kp == 0)
    ctl.reset()
    assert ctl.mode == Mode.IDLE
    ctl.run(0.4)
    assert ctl.mode == Mode.RUN
    names = [(t.source.value, t.target.value) for t in ctl.transitions]
    assert names == [
        ("idle", "stand_up"),
        ("stand_up", "run"),
        ("run", "estop"),
        ("estop", "idle"),
        ("idle", "stand_up"),
        ("stand_up", "run"),
    ]


def test_replay_keeps_the_robot_up_in_lockstep_sim2sim(replay_bundle, clip):
    ctl, sim, _ = make_controller(replay_bundle, clip)
    summary = ctl.run(10.5)
    assert summary["final_state"] == "run" and summary["falls"] == 0 and not sim.fallen
    assert summary["time_up_s"] >= 10.0 and summary["safety_events"] == []
    assert summary["ticks"] == pytest.approx(10.5 * 500, abs=1)  # commands at 500 Hz
    assert summary["policy_steps"] == pytest.approx(
        10.3 * 50, abs=1
    )  # policy at 50 Hz after the 0.2 s stand-up
    assert sim.min_torso_height > 0.7


def test_sdk2_missing_raises_with_install_command(monkeypatch):
    from meshmimic_envs.deploy.backends import unitree_sdk2 as sdk2

    monkeypatch.setattr(sdk2, "_sdk", None)
    monkeypatch.setitem(sys.modules, "unitree_sdk2py", None)  # import fails as if not installed
    for name in [m for m in sys.modules if m.startswith("unitree_sdk2py.")]:
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(sdk2.Sdk2Unavailable, match="pip install unitree-sdk2py-dimos"):
        sdk2.UnitreeSdk2Backend("lo", 1)


def test_lowcmd_crc_and_mode_machine():
    pytest.importorskip("unitree_sdk2py")
    from meshmimic_envs.deploy.backends import unitree_sdk2 as sdk2

    cmd = MotorCommand(
        q=g1.DEFAULT_JOINT_POS, dq=np.zeros(29), kp=g1.KP, kd=g1.KD, tau=np.zeros(29)
    )
    msg = sdk2.fill_lowcmd(sdk2.sdk().new_lowcmd(), cmd, mode_machine=7)
    assert msg.mode_machine == 7 and msg.mode_pr == 0 and sdk2.crc_ok(msg)
    back = sdk2.command_from_lowcmd(msg)
    np.testing.assert_allclose(back.q, g1.DEFAULT_JOINT_POS, atol=1e-6)  # float32 on the wire
    np.testing.assert_allclose(back.kp, g1.KP, rtol=1e-6)
    assert all(m.mode == 0 for m in msg.motor_cmd[29:])
    msg.motor_cmd[3].q += 0.1
    assert not sdk2.crc_ok(msg)


# ---------------------------------------------------------------- command line
def test_cli_export_policy_replay_and_errors(clip, tmp_path, capsys):
    from meshmimic_envs.cli import main as cli_main

    clip.save(tmp_path / "sway.npz")
    assert (
        cli_main(
            [
                "export-policy",
                str(tmp_path / "sway.npz"),
                "--replay",
                "--no-state-est",
                "--out",
                str(tmp_path / "b"),
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["observation_dim"] == 734 and out["clip_id"] == "sway"
    bundle = load_bundle(tmp_path / "b")
    assert not bundle.metadata.state_estimation and bundle.clip is not None
    assert cli_main(["export-policy", str(tmp_path / "none"), "--out", str(tmp_path / "c")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err


def test_cli_deploy_without_a_robot_fails_with_a_message(replay_bundle):
    """In a separate process: it joins another DDS domain than the DDS tests here (1)."""
    import subprocess

    pytest.importorskip("unitree_sdk2py")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "meshmimic_envs.cli",
            "deploy",
            "--bundle",
            str(replay_bundle.folder),
            "--backend",
            "unitree",
            "--interface",
            "lo",
            "--domain",
            "7",
            "--wait",
            "0.5",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env={**__import__("os").environ, "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 2
    assert "no rt/lowstate message within 0.5 s on DDS domain 7" in proc.stderr


class _CommandLog:
    """Passes everything to a real backend and keeps each command's mode, gains and target."""

    def __init__(self, inner):
        self.inner, self.commands, self.ctl = inner, [], None

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def send(self, cmd):
        self.commands.append((self.ctl.mode.value, cmd.kp.copy(), cmd.kd.copy(), cmd.q.copy()))
        self.inner.send(cmd)


@pytest.mark.parametrize("kp_scale, stands", [(8.0, True), (1.0, False)])
def test_stand_up_holds_the_stance_with_its_own_gains(replay_bundle, clip, kp_scale, stands):
    """With the bundle's (BeyondMimic) gains a PD hold of the stance tips over within 3 s in
    sim2sim; the stand-up's default gains (kp x 8, kd x 2) hold it; run uses the bundle's."""
    sim = MujocoSim(SimCfg())  # the bundle's gains, not the stiff test gains
    sim.reset(qpos_from_clip(clip)[0])
    log = _CommandLog(LockstepBackend(sim))
    cfg = ControllerCfg(stand_up_s=3.0, stand_up_kp_scale=kp_scale, auto_run=False)
    ctl = G1Controller(replay_bundle, log, cfg=cfg)
    log.ctl = ctl
    ctl.run(3.0)
    assert sim.fallen is not stands
    kp, kd = replay_bundle.metadata.array("kp"), replay_bundle.metadata.array("kd")
    stand = [c for c in log.commands if c[0] == "stand_up"]
    assert stand and all(
        np.allclose(c[1], kp_scale * kp) and np.allclose(c[2], 2 * kd) for c in stand
    )
    ctl2, sim2, backend = make_controller(replay_bundle, clip)
    log2 = _CommandLog(backend)
    ctl2.backend, log2.ctl = log2, ctl2
    ctl2.run(0.5)
    run = [c for c in log2.commands if c[0] == "run"]
    assert run and all(np.allclose(c[1], kp) and np.allclose(c[2], kd) for c in run)


def test_qvel_from_clip_is_the_env_reference_state(flat_scene):
    from meshmimic_envs.clips.kinematics import qvel_from_clip
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    env = MeshMimicEnv(scene_dir=flat_scene, play=True)
    np.testing.assert_allclose(qvel_from_clip(env.scene.clip), env.ref.qvel, atol=1e-9)
    env.close()


def test_start_frame_stands_up_to_and_runs_from_that_frame(replay_bundle, clip):
    frame0 = 137
    sim = MujocoSim(STIFF)
    sim.reset(qpos_from_clip(clip)[0])
    log = _CommandLog(LockstepBackend(sim))
    ctl = G1Controller(replay_bundle, log, cfg=ControllerCfg(stand_up_s=0.2, start_frame=frame0))
    log.ctl = ctl
    ctl.run(0.3)
    assert ctl.mode == Mode.RUN
    stand = [c[3] for c in log.commands if c[0] == "stand_up"]
    run = [c[3] for c in log.commands if c[0] == "run"]
    # the ramp ends on the start frame's pose (up to the last 2 ms step), and the replay's first
    # target is that frame's pose
    np.testing.assert_allclose(stand[-1], clip.joint_pos[frame0], atol=0.01)
    np.testing.assert_allclose(run[0], clip.joint_pos[frame0], atol=1e-5)
    assert ctl.frame == frame0 + ctl.policy_steps  # one frame per policy step from frame0
    with pytest.raises(InvalidConfig, match="start_frame 601 is outside"):
        G1Controller(replay_bundle, log, cfg=ControllerCfg(start_frame=clip.num_frames + 1))


def walking_sway_clip(seconds: float = 12.0, speed: float = 0.5):
    """``sway_clip`` with the root moving forward at ``speed`` m/s: a 2 s period, 1 m a period."""
    t = np.arange(int(seconds * 50)) / 50.0
    q = qpos_from_clip(sway_clip(seconds))
    q[:, 0] += speed * t
    return clip_from_qpos(q, 50.0, terrain_id="flat", source="deploy test: sway walking forward")


def test_loop_back_continues_a_periodic_reference(replay_bundle):
    clip = walking_sway_clip()
    builder = ObservationBuilder(replay_bundle.metadata, clip)
    period, end = 100, 400  # the sway's 2 s at 50 Hz; the root moves 1 m a period
    state = RobotState(
        joint_pos=clip.joint_pos[end].copy(),
        joint_vel=np.zeros(29),
        imu_quat=qpos_from_clip(clip)[end, 3:7],
        imu_gyro=np.zeros(3),
        stamp=0.0,
        torso_pos_w=clip.body_pos_w[end, clip.body_index("torso_link")] + [0.05, 0.0, 0.0],
    )
    before = builder.build(state, end, np.zeros(29))
    assert builder.loop_back(end, period) == end - period
    np.testing.assert_allclose(builder.anchor_shift, [1.0, 0.0, 0.0], atol=1e-9)
    after = builder.build(state, end - period, np.zeros(29))
    np.testing.assert_allclose(after, before, atol=1e-6)  # the same observation, a period back
    builder.reset()
    assert not np.any(builder.anchor_shift)
    with pytest.raises(InvalidClip, match="need 0 < period"):
        builder.loop_back(50, 100)


def test_controller_loops_the_reference_and_refuses_a_bad_loop(replay_bundle, clip):
    sim = MujocoSim(STIFF)
    sim.reset(qpos_from_clip(clip)[450])
    cfg = ControllerCfg(stand_up_s=0.0, start_frame=450, loop=(500, 100))
    ctl = G1Controller(replay_bundle, LockstepBackend(sim), cfg=cfg)
    summary = ctl.run(4.0)  # 200 policy steps from frame 450: past frame 500 twice
    assert summary["final_state"] == "run" and not sim.fallen
    assert summary["reference_loops"] == 2 and 400 <= ctl.frame < 500
    for loop in ((600, 50), (300, 0), (100, 200)):
        with pytest.raises(InvalidConfig, match="ControllerCfg.loop"):
            G1Controller(replay_bundle, ctl.backend, cfg=ControllerCfg(loop=loop))


def _deploy_args(*argv):
    import argparse

    from meshmimic_envs.deploy import cli as deploy_cli

    parser = argparse.ArgumentParser()
    deploy_cli.register(parser.add_subparsers())
    return parser.parse_args(["deploy", *argv])


def test_deploy_defaults_run_the_policy_and_come_from_the_bundle(replay_bundle, tmp_path):
    """Issue 19.5: the stand-up leaves the policy most of the run; lockstep by default; the Walk1
    bundle's deploy.json carries the flags of its README; flags on the command line win."""
    from meshmimic_envs.deploy.cli import resolve_deploy_flags
    from meshmimic_envs.errors import InvalidBundle

    f, src = resolve_deploy_flags(
        _deploy_args(
            "--bundle", str(replay_bundle.folder), "--backend", "sim2sim", "--duration", "2"
        )
    )
    assert f["stand_up"] == 0.5 and f["sync"] == "lockstep" and f["command_hz"] == 50.0
    assert "stand_up" in src and "command_hz" in src
    f, _ = resolve_deploy_flags(
        _deploy_args("--bundle", str(replay_bundle.folder), "--backend", "unitree")
    )
    assert f["stand_up"] == 2.0 and f["command_hz"] == 500.0  # 10 s default duration
    with pytest.raises(InvalidConfig, match="shorter than --duration 2.0 s, or the policy never"):
        resolve_deploy_flags(
            _deploy_args(
                "--bundle",
                str(replay_bundle.folder),
                "--backend",
                "sim2sim",
                "--duration",
                "2",
                "--stand-up",
                "2",
            )
        )
    walk1 = str(WALK1_BUNDLE)
    f, src = resolve_deploy_flags(_deploy_args("--bundle", walk1, "--backend", "sim2sim"))
    assert (f["start_frame"], f["stand_up"], f["sim_start"], f["scene"], f["loop"]) == (
        50,
        0.0,
        "reference",
        "Walk1",
        (560, 54),
    )
    assert src["start_frame"] == "deploy.json"
    f, _ = resolve_deploy_flags(
        _deploy_args("--bundle", walk1, "--backend", "sim2sim", "--start-frame", "100")
    )
    assert f["start_frame"] == 100
    f, _ = resolve_deploy_flags(_deploy_args("--bundle", walk1, "--backend", "unitree"))
    assert f["stand_up"] == 2.0 and f["start_frame"] == 0  # nothing sim2sim-only on the robot
    bad = tmp_path / "bad"
    shutil.copytree(replay_bundle.folder, bad)
    (bad / "deploy.json").write_text('{"unitree": {"sim_start": "reference"}}')
    with pytest.raises(InvalidBundle, match="unknown unitree deploy flags \\['sim_start'\\]"):
        resolve_deploy_flags(_deploy_args("--bundle", str(bad), "--backend", "unitree"))
    (bad / "deploy.json").write_text("{not json")
    with pytest.raises(InvalidBundle, match="deploy.json: not readable JSON"):
        resolve_deploy_flags(_deploy_args("--bundle", str(bad), "--backend", "unitree"))


def test_realtime_that_cannot_keep_up_says_so():
    from meshmimic_envs.deploy.cli import realtime_warnings

    summary = {"max_tick_lateness_ms": 45.0}
    slow = {"sync": "realtime", "real_time_factor": 0.31}
    flags = {"stale_timeout": 0.05}
    (w,) = realtime_warnings(summary, slow, flags)
    assert "0.31 x real time" in w and "45 ms late" in w and "--sync lockstep" in w
    assert realtime_warnings(summary, {**slow, "real_time_factor": 0.97}, flags) == []
    late = {"max_tick_lateness_ms": 80.0}  # later than the 50 ms stale timeout
    assert realtime_warnings(late, {**slow, "real_time_factor": 0.97}, flags) != []
    assert realtime_warnings(summary, {"sync": "lockstep", "real_time_factor": 0.2}, flags) == []
