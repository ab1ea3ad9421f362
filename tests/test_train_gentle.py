"""The gentle training distribution: same MDP and spaces, smaller perturbations, usual play env."""

import gymnasium as gym
import numpy as np

import meshmimic_envs.train.gentle as gentle


def test_gentle_env_keeps_the_mdp_and_scales_the_perturbations():
    env = gym.make("MeshMimic-Walk1-v0", gentle=True).unwrapped
    base = gym.make("MeshMimic-Walk1-v0").unwrapped
    assert env.observation_space == base.observation_space
    assert env.action_space == base.action_space
    assert list(env.cfg.rewards) == list(base.cfg.rewards)
    assert list(env.cfg.terminations) == list(base.cfg.terminations)
    assert env.cfg.policy_noise and env.cfg.sampling.adaptive and env.cfg.randomization.enabled
    assert env.cfg.randomization.friction_range == gentle.GENTLE_FRICTION
    np.testing.assert_allclose(
        env.cfg.sampling.root_lin_vel_noise,
        np.multiply(gentle.GENTLE_SCALE, base.cfg.sampling.root_lin_vel_noise),
    )
    # no push within an episode of the 12 s clip
    obs, _ = env.reset(seed=0)
    assert env.randomizer.next_push_time > 1e6
    env.close()
    base.close()


def test_gentle_play_env_is_the_usual_play_env():
    a = gym.make("MeshMimic-Walk1-v0", gentle=True, play=True).unwrapped
    b = gym.make("MeshMimic-Walk1-v0", play=True).unwrapped
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    for key in ("policy", "critic"):
        np.testing.assert_array_equal(oa[key], ob[key])
    act = np.full(a.action_space.shape, 0.1)
    ra, rb = a.step(act)[1], b.step(act)[1]
    assert ra == rb
    a.close()
    b.close()
