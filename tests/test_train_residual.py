"""Residual actions (PD target = reference pose + scale * a): the same MDP as ``-v0`` under an
affine change of the action, the zero action replays the clip, and an exported residual policy
acts on the usual controller as it did in training."""

import json

import gymnasium as gym
import numpy as np
import pytest

import meshmimic_envs.train.residual  # noqa: F401  (registers the -Residual ids)
from meshmimic_envs.deploy.bundle import load_bundle
from meshmimic_envs.deploy.export import export_policy, run_action_offset
from meshmimic_envs.errors import InvalidBundle


def offset(env) -> np.ndarray:
    return (env.ref.joint_pos[env.frame] - env.nominal_joint_pos) / env.action_scale


def test_residual_action_is_the_default_action_plus_the_reference_offset():
    res = gym.make("MeshMimic-Walk1-Residual-v0", play=True).unwrapped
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
    env = gym.make("MeshMimic-Walk1-GentleResidual-v0", play=True).unwrapped
    env.reset(options={"frame": 40})
    for _ in range(3):
        frame = env.frame
        env.step(np.zeros(29))
        np.testing.assert_allclose(env.data.ctrl[env.ctrl_index], env.ref.joint_pos[frame])
    env.close()


def test_exported_residual_policy_acts_as_in_training(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from meshmimic_envs.train.policy import AsymmetricActorCriticPolicy

    env_id = "MeshMimic-Walk1-GentleResidual-v0"
    venv = DummyVecEnv([lambda: gym.make(env_id, play=True)])
    model = PPO(
        AsymmetricActorCriticPolicy,
        venv,
        n_steps=8,
        batch_size=8,
        device="cpu",
        seed=0,
        policy_kwargs={"net_arch": {"pi": [32, 32], "vf": [16]}},
    )
    run = tmp_path / "run"
    run.mkdir()
    model.save(run / "model.zip")
    config = {"scenes": ["Walk1"], "env_id": env_id, "imports": ["meshmimic_envs.train.residual"]}
    (run / "config.json").write_text(json.dumps({"train": config}))
    assert run_action_offset(config) == "reference"

    bundle = load_bundle(export_policy(run, None, None, tmp_path / "bundle"))
    assert "residual" in bundle.metadata.source
    env = gym.make(env_id, play=True).unwrapped
    obs, _ = env.reset(options={"frame": 100})
    for _ in range(3):
        a_res, _ = model.predict(obs, deterministic=True)
        expected = a_res + offset(env)  # what the controller must send: q0 + scale * this
        np.testing.assert_allclose(bundle.act(obs["policy"]), expected, atol=1e-5)
        obs, *_ = env.step(a_res)
    env.close()


def test_run_action_offset_of_default_and_unknown_runs():
    assert run_action_offset({"scenes": ["Walk1"]}) == "default"
    assert (
        run_action_offset(
            {"env_id": "MeshMimic-Walk1-Gentle-v0", "imports": ["meshmimic_envs.train.gentle"]}
        )
        == "default"
    )
    with pytest.raises(InvalidBundle, match="not registered"):
        run_action_offset({"env_id": "MeshMimic-Nope-Residual-v0"})
