"""A -NoStateEst warm start from a state-estimation run: the new networks compute what the old ones
computed with the two dropped terms at their running mean, and the folder loads as --init."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.train.warmstart import (
    drop_state_estimation,
    no_state_est_env_id,
    state_estimation_columns,
)

ENV_ID = "MeshMimic-Walk1-v0"
RESIDUAL = {"gentle": True, "action_offset": "reference"}
LEGACY_ID = "MeshMimic-Walk1-GentleResidual-v0"
"""The id the committed Walk1 bundle's source run was trained on (old form, not registered)."""


def _policy(venv):
    from stable_baselines3 import PPO

    from meshmimic_envs.train.policy import AsymmetricActorCriticPolicy

    return PPO(
        AsymmetricActorCriticPolicy,
        venv,
        n_steps=16,
        batch_size=16,
        n_epochs=1,
        device="cpu",
        seed=0,
        policy_kwargs={"net_arch": {"pi": [32, 32], "vf": [24]}},
    )


def _venv(env_id, **kwargs):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    return VecNormalize(
        DummyVecEnv([lambda: gym.make(env_id, play=True, **kwargs)]), norm_reward=False
    )


def _act_and_value(model, venv, obs):
    tensor, _ = model.policy.obs_to_tensor(venv.normalize_obs(obs))
    with torch.no_grad():
        action = model.policy.get_distribution(tensor).mode()
        value = model.policy.predict_values(tensor)
    return action.numpy()[0], float(value[0, 0])


@pytest.fixture(scope="module")
def source_run(tmp_path_factory):
    """A small PPO run on the state-estimation env, trained one update so that its Adam moments
    and observation statistics are not trivial."""
    run = tmp_path_factory.mktemp("source")
    venv = _venv(ENV_ID, **RESIDUAL)
    model = _policy(venv)
    model.learn(total_timesteps=16)
    model.save(run / "model.zip")
    venv.save(str(run / "vecnormalize.pkl"))
    config = {
        "algo": "ppo",
        "scenes": ["Walk1"],
        "env_id": LEGACY_ID,  # a run record of the old form: migrated on reading
        "state_estimation": True,
        "imports": ["meshmimic_envs.train.residual"],
    }
    (run / "config.json").write_text(json.dumps({"train": config}))
    return run, model, venv


def test_warm_start_keeps_the_actor_and_critic_at_the_dropped_terms_mean(source_run, tmp_path):
    run, src_model, src_venv = source_run
    out = drop_state_estimation(run, tmp_path / "init")
    config = json.loads((out / "config.json").read_text())
    new_id, kwargs = config["train"]["env_id"], config["train"]["env_kwargs"]
    assert new_id == "MeshMimic-Walk1-NoStateEst-v0" and kwargs == RESIDUAL
    assert config["train"]["state_estimation"] is False
    (env,) = config["env"]  # the resolved env config, without the two terms
    assert env["state_estimation"] is False and env["action_offset"] == "reference"
    assert "ref_anchor_pos_b" not in env["observations"]["policy"]

    from stable_baselines3.common.vec_env import VecNormalize

    new_venv = VecNormalize.load(str(out / "vecnormalize.pkl"), _venv(new_id, **kwargs).venv)
    new_model = _policy(new_venv)
    new_model.set_parameters(str(out / "model.zip"), exact_match=True, device="cpu")

    keep, obs_dim = state_estimation_columns()
    src_env = gym.make(ENV_ID, play=True, **RESIDUAL).unwrapped
    new_env = gym.make(new_id, play=True, **kwargs).unwrapped
    rms = src_venv.obs_rms["policy"]
    for frame in (0, 100, 250):
        obs, _ = src_env.reset(options={"frame": frame})
        obs_new, _ = new_env.reset(options={"frame": frame})
        # the env's -NoStateEst layout is the state-estimation one without the dropped columns
        assert obs["policy"].shape == (obs_dim,)
        np.testing.assert_array_equal(obs_new["policy"], obs["policy"][keep])
        np.testing.assert_array_equal(obs_new["critic"], obs["critic"])
        at_mean = {k: v.copy() for k, v in obs.items()}
        dropped = np.setdiff1d(np.arange(obs_dim), keep)
        at_mean["policy"][dropped] = rms.mean[dropped]
        a_src, v_src = _act_and_value(src_model, src_venv, {k: v[None] for k, v in at_mean.items()})
        a_new, v_new = _act_and_value(new_model, new_venv, {k: v[None] for k, v in obs_new.items()})
        np.testing.assert_allclose(a_new, a_src, rtol=0, atol=1e-5)
        assert v_new == pytest.approx(v_src, abs=1e-5)
    src_env.close()
    new_env.close()
    # the warm start trains: one PPO update through the sliced Adam moments
    new_model.learn(total_timesteps=16)


def test_warm_start_refuses_runs_it_cannot_convert(source_run, tmp_path):
    run, *_ = source_run
    out = drop_state_estimation(run, tmp_path / "init")
    with pytest.raises(InvalidConfig, match="already a -NoStateEst run"):
        drop_state_estimation(out, tmp_path / "again")
    with pytest.raises(InvalidConfig, match="no model.zip"):
        drop_state_estimation(tmp_path / "missing", tmp_path / "x")
    with pytest.raises(InvalidConfig, match="not -NoStateEst"):
        no_state_est_env_id("MeshMimic-Walk1-NoStateEst-v0")
    assert not (tmp_path / "again").exists() and not (tmp_path / "x").exists()
