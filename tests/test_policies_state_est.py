"""A state-estimation warm start from a -NoStateEst run (``add_state_estimation``, issue 16's
ablation): the widened actor acts exactly as the old one whatever the two added terms hold, the
critic is unchanged, the added terms' statistics are the critic's, and the folder trains and
loads."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.train.warmstart import add_state_estimation, state_estimation_columns

SCENE = "Walk1"
RESIDUAL = {"gentle": True, "action_offset": "reference"}


def _venv(state_estimation: bool):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    env_id = f"MeshMimic-{SCENE}-v0" if state_estimation else f"MeshMimic-{SCENE}-NoStateEst-v0"
    return VecNormalize(
        DummyVecEnv([lambda: gym.make(env_id, play=True, **RESIDUAL)]), norm_reward=False
    )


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
        policy_kwargs={"net_arch": {"pi": [32, 32], "vf": [24]}, "critic_keys": ("critic",)},
    )


def _act_and_value(model, venv, obs):
    tensor, _ = model.policy.obs_to_tensor(venv.normalize_obs({k: v[None] for k, v in obs.items()}))
    with torch.no_grad():
        action = model.policy.get_distribution(tensor).mode()
        value = model.policy.predict_values(tensor)
    return action.numpy()[0], float(value[0, 0])


@pytest.fixture(scope="module")
def source_run(tmp_path_factory):
    """A small -NoStateEst PPO run (critic on the critic group alone), one update trained."""
    run = tmp_path_factory.mktemp("nose")
    venv = _venv(False)
    model = _policy(venv)
    model.learn(total_timesteps=16)
    model.save(run / "model.zip")
    venv.save(str(run / "vecnormalize.pkl"))
    train = {"algo": "ppo", "scenes": [SCENE], "state_estimation": False, "critic_obs": "critic"}
    train["env_kwargs"] = RESIDUAL
    (run / "config.json").write_text(json.dumps({"train": train}))
    return run, model, venv


def test_added_terms_change_nothing_until_trained(source_run, tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    run, src_model, src_venv = source_run
    out = add_state_estimation(run, tmp_path / "init")
    config = json.loads((out / "config.json").read_text())
    assert config["train"]["state_estimation"] is True
    assert config["warm_start"]["added_policy_terms"] == ["ref_anchor_pos_b", "base_lin_vel_b"]

    keep, obs_dim = state_estimation_columns()
    added = np.setdiff1d(np.arange(obs_dim), keep)
    new_venv = VecNormalize.load(str(out / "vecnormalize.pkl"), _venv(True).venv)
    rms, src_rms = new_venv.obs_rms["policy"], src_venv.obs_rms["policy"]
    np.testing.assert_array_equal(rms.mean[keep], src_rms.mean)
    np.testing.assert_array_equal(rms.mean[added], src_venv.obs_rms["critic"].mean[added])
    new_model = PPO.load(out / "model.zip", env=new_venv, device="cpu")  # the saved space is wider
    assert new_model.policy.mlp_extractor.policy_net[0].weight.shape[1] == obs_dim

    src_env = gym.make(f"MeshMimic-{SCENE}-NoStateEst-v0", play=True, **RESIDUAL).unwrapped
    new_env = gym.make(f"MeshMimic-{SCENE}-v0", play=True, **RESIDUAL).unwrapped
    for frame in (0, 100, 250):
        obs_src, _ = src_env.reset(options={"frame": frame})
        obs_new, _ = new_env.reset(options={"frame": frame})
        np.testing.assert_array_equal(obs_new["policy"][keep], obs_src["policy"])
        a_src, v_src = _act_and_value(src_model, src_venv, obs_src)
        a_new, v_new = _act_and_value(new_model, new_venv, obs_new)
        np.testing.assert_allclose(a_new, a_src, rtol=0, atol=1e-5)
        assert v_new == pytest.approx(v_src, abs=1e-5)
        obs_new["policy"][added] += 3.0  # the added terms do not move the actor yet
        np.testing.assert_allclose(
            _act_and_value(new_model, new_venv, obs_new)[0], a_src, rtol=0, atol=1e-5
        )
    src_env.close()
    new_env.close()
    new_model.learn(total_timesteps=16)  # one update through the widened Adam moments
    w = new_model.policy.mlp_extractor.policy_net[0].weight.detach().numpy()
    assert np.abs(w[:, added]).max() > 0  # and now the new columns learn


def test_add_state_estimation_refuses_what_it_cannot_widen(source_run, tmp_path):
    run, *_ = source_run
    out = add_state_estimation(run, tmp_path / "init")
    with pytest.raises(InvalidConfig, match="not a -NoStateEst run"):
        add_state_estimation(out, tmp_path / "again")
    with pytest.raises(InvalidConfig, match="no model.zip"):
        add_state_estimation(tmp_path / "missing", tmp_path / "x")
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    (legacy / "model.zip").write_bytes((run / "model.zip").read_bytes())
    config = json.loads((run / "config.json").read_text())
    config["train"]["critic_obs"] = "policy+critic"
    (legacy / "config.json").write_text(json.dumps(config))
    with pytest.raises(InvalidConfig, match="critic_obs 'policy\\+critic'"):
        add_state_estimation(legacy, tmp_path / "y")
    assert not any((tmp_path / n).exists() for n in ("again", "x", "y"))
