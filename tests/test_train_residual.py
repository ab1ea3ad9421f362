"""Residual actions (PD target = reference pose + scale * a): the same MDP as ``-v0`` under an
affine change of the action, the zero action replays the clip, and an exported residual policy
acts on the usual controller as it did in training."""

import gymnasium as gym
import numpy as np
import pytest

from meshmimic_envs.deploy.bundle import load_bundle
from meshmimic_envs.deploy.export import export_policy, run_action_offset
from meshmimic_envs.errors import MeshMimicError


def offset(env) -> np.ndarray:
    return (env.ref.joint_pos[env.frame] - env.nominal_joint_pos) / env.action_scale


def test_residual_action_is_the_default_action_plus_the_reference_offset():
    res = gym.make("MeshMimic-Walk1-v0", action_offset="reference", play=True).unwrapped
    base = gym.make("MeshMimic-Walk1-v0", play=True).unwrapped
    assert res.observation_space == base.observation_space
    assert res.action_space == base.action_space
    o_res, _ = res.reset(seed=0)
    o_base, _ = base.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(15):
        a = rng.normal(0.0, 0.3, 29)
        full = a + offset(res)
        o_res, r_res, t_res, _, i_res = res.step(a)
        o_base, r_base, t_base, _, _ = base.step(full)
        for key in ("policy", "critic"):
            np.testing.assert_allclose(o_res[key], o_base[key], rtol=0, atol=1e-6)
        assert r_res == pytest.approx(r_base, abs=1e-9) and t_res == t_base
        np.testing.assert_allclose(res.action, full)  # the env records the default-relative action
    res.close()
    base.close()


def test_zero_residual_targets_the_reference_pose():
    env = gym.make(
        "MeshMimic-Walk1-v0", gentle=True, action_offset="reference", play=True
    ).unwrapped
    env.reset(options={"frame": 40})
    for _ in range(3):
        frame = env.frame
        env.step(np.zeros(29))
        np.testing.assert_allclose(env.data.ctrl[env.ctrl_index], env.ref.joint_pos[frame])
    env.close()


RESIDUAL_ID = "MeshMimic-Walk1-v0"
RESIDUAL = {"gentle": True, "action_offset": "reference"}


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory):
    """A small (untrained) PPO on the residual env, saved as a run folder and exported."""
    from stable_baselines3.common.vec_env import DummyVecEnv
    from untrained_runs import untrained_run

    tmp_path = tmp_path_factory.mktemp("residual")
    venv = DummyVecEnv([lambda: gym.make(RESIDUAL_ID, play=True, **RESIDUAL)])
    run = tmp_path / "run"
    # the old form of a run record: a residual variant id (no longer registered), the import it
    # needed, no recorded env config; the loader migrates it
    config = {
        "scenes": ["Walk1"],
        "env_id": "MeshMimic-Walk1-GentleResidual-v0",
        "imports": ["meshmimic_envs.train.residual"],
    }
    model = untrained_run(venv, run, config)
    assert run_action_offset(config) == "reference"
    bundle = load_bundle(export_policy(run, None, None, tmp_path / "bundle"))
    return model, bundle


def test_exported_residual_policy_acts_as_in_training(residual_run):
    model, bundle = residual_run
    assert "residual" in bundle.metadata.source
    env = gym.make(RESIDUAL_ID, play=True, **RESIDUAL).unwrapped
    obs, _ = env.reset(options={"frame": 100})
    for _ in range(3):
        a_res, _ = model.predict(obs, deterministic=True)
        expected = a_res + offset(env)  # what the controller must send: q0 + scale * this
        np.testing.assert_allclose(bundle.act(obs["policy"]), expected, atol=1e-5)
        obs, *_ = env.step(a_res)
    env.close()


@pytest.mark.parametrize("start_frame", [0, 120])
def test_controller_on_the_env_physics_retraces_the_env(residual_run, start_frame):
    """The whole deploy path (observation builder, ONNX bundle with the baked offset, controller
    timing, heading alignment, start frame) on the sim2sim simulator with the env's physics
    (position servos, 5 ms step, no delay, friction 0.6) follows the env's play-mode trajectory
    step for step (the env acts with the same ONNX policy, as a residual; the previous test ties
    it to the SB3 model)."""
    from meshmimic_envs.clips import qpos_from_clip
    from meshmimic_envs.clips.kinematics import qvel_from_clip
    from meshmimic_envs.deploy.backends.mujoco_sim import LockstepBackend, MujocoSim, SimCfg
    from meshmimic_envs.deploy.controller import ControllerCfg, G1Controller
    from meshmimic_envs.deploy.safety import SafetyCfg
    from meshmimic_envs.scenes import load_scene

    _, bundle = residual_run
    env = gym.make(RESIDUAL_ID, play=True, **RESIDUAL).unwrapped
    obs, _ = env.reset(options={"frame": start_frame})
    scene = load_scene("Walk1")
    sim_cfg = SimCfg(timestep=0.005, motor_delay_s=0.0, foot_friction=0.6, actuation="position")
    sim = MujocoSim(sim_cfg, scene.terrain)
    sim.reset(qpos_from_clip(scene.clip)[start_frame], qvel_from_clip(scene.clip)[start_frame])
    # the env clamps no target: off here the range and rate clamps (the first target may jump
    # further than 20 ms at the speed limit, an untrained policy may aim past a joint's range)
    ctl_cfg = ControllerCfg(
        stand_up_s=0.0,
        command_hz=50.0,
        start_frame=start_frame,
        safety=SafetyCfg(velocity_limit_factor=1e6, target_margin=-10.0),
    )
    ctl = G1Controller(bundle, LockstepBackend(sim), cfg=ctl_cfg)
    ctl.start()
    for step in range(25):
        obs, _, terminated, _, _ = env.step(bundle.act(obs["policy"]) - offset(env))
        ctl.tick()  # one policy step and its command (50 Hz commands), then 20 ms of physics
        ctl.backend.sleep_until(ctl.backend.now() + 0.02)
        assert ctl.frame == env.frame
        np.testing.assert_allclose(sim.data.qpos, env.data.qpos, rtol=0, atol=1e-8, err_msg=step)
        if terminated:
            break
    assert ctl.safety.clamp_counts["torque"] == 0
    env.close()


def test_run_action_offset_of_default_and_unknown_runs():
    assert run_action_offset({"scenes": ["Walk1"]}) == "default"
    assert (
        run_action_offset(
            {"env_id": "MeshMimic-Walk1-Gentle-v0", "imports": ["meshmimic_envs.train.gentle"]}
        )
        == "default"
    )
    with pytest.raises(MeshMimicError, match="MeshMimic-Nope-v0"):
        run_action_offset({"env_id": "MeshMimic-Nope-Residual-v0"})


def test_run_action_offset_of_a_recorded_env_config():
    """A new run record carries its resolved env config: no id, no registry needed."""
    from meshmimic_envs.envs.config import tracking_cfg

    env = tracking_cfg(scene="Walk1", gentle=True, action_offset="reference").to_dict()
    record = {"train": {"env_id": "not-a-registered-id"}, "env": [env]}
    assert run_action_offset(record) == "reference"
    env["action_offset"] = "default"
    assert run_action_offset(record) == "default"
