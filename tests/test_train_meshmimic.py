"""Training on the real MeshMimic env: SB3's check_env, a tiny asymmetric PPO run with its
evaluation and video, and the actor's independence of the critic terms on real observations.

Uses the env engineer's synthetic test scene (the G1 squatting on flat ground beside a box),
registered under a name of its own; every built dataset scene gets a smoke test, skipped while
none is built.
"""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import meshmimic_envs  # noqa: F401  (registers the ids)
from meshmimic_envs.envs.registration import register_scene
from meshmimic_envs.envs.testing import make_test_scene
from meshmimic_envs.scenes import CANONICAL_SCENES, list_scenes
from meshmimic_envs.train.config import PPOCfg, TrainCfg
from meshmimic_envs.train.train import build_model, make_vec_env, train

SCENE = "TrainTestSquat"
BUILT = [s for s in list_scenes() if s in CANONICAL_SCENES]  # not a user's own scenes


@pytest.fixture(scope="module")
def squat_scene(tmp_path_factory):
    folder = make_test_scene(
        tmp_path_factory.mktemp("train_scenes") / SCENE, motion="squat", seconds=1.0
    )
    register_scene(scene_dir=folder, name=SCENE)
    return SCENE


def real_cfg(tmp_path, scene, **kw) -> TrainCfg:
    base = dict(
        scenes=(scene,),
        timesteps=128,
        num_envs=1,
        vec_env="dummy",
        ppo=PPOCfg(n_steps=64, batch_size=64),
        checkpoint_every=0,
        eval_episodes=1,
        video=False,
        out=str(tmp_path / "run"),
    )
    base.update(kw)
    return TrainCfg(**base)


def test_sb3_check_env(squat_scene):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(f"MeshMimic-{squat_scene}-v0").unwrapped
    with pytest.warns(UserWarning, match="symmetric and normalized Box action space"):
        check_env(env, warn=True, skip_render_check=True)  # the +-5 action bound is by design


def test_tiny_ppo_on_meshmimic_with_eval_video(tmp_path, squat_scene):
    run = train(
        real_cfg(tmp_path, squat_scene, video=True, video_stride=25)
    )  # rendering is slow here
    ev = json.loads((run / "eval.json").read_text())
    # a 1 s clip at 50 Hz has 51 frames, so an episode lasts at most 50 control steps
    assert 1 <= ev["episode_length"] <= 50
    assert np.isfinite(ev["mpkpe_mm"]) and ev["mpkpe_mm"] >= 0
    assert (run / "eval.mp4").stat().st_size > 1000
    progress = (run / "progress.csv").read_text().splitlines()[0]
    assert (
        "tracking/reward_body_pos_error_exp" in progress and "tracking/error_body_pos" in progress
    )


def test_actor_reads_only_policy_terms_of_the_real_env(tmp_path, squat_scene):
    cfg = real_cfg(tmp_path, squat_scene)
    venv = make_vec_env(cfg)
    model = build_model(cfg, venv)
    obs = venv.reset()
    m = model.policy.mlp_extractor
    assert m.policy_net[0].in_features == obs["policy"].shape[1]
    assert m.value_net[0].in_features == obs["critic"].shape[1]  # critic_obs "critic"
    a0 = model.predict(obs, deterministic=True)[0]
    shifted = dict(obs, critic=obs["critic"] + 1.0)
    np.testing.assert_array_equal(model.predict(shifted, deterministic=True)[0], a0)
    venv.close()


@pytest.mark.skipif(
    not BUILT, reason="no scene is built under datasets/ (meshmimic build-scene NAME)"
)
@pytest.mark.parametrize("scene", BUILT or ["none"])
def test_built_scenes_make_a_training_env(tmp_path, scene):
    cfg = real_cfg(tmp_path, scene)
    venv = make_vec_env(cfg)
    model = build_model(cfg, venv)
    obs = venv.reset()
    action = model.predict(obs, deterministic=True)[0]
    assert action.shape == (1, 29)
    venv.close()
