"""Gymnasium wrappers on the MeshMimic envs: our moviepy-free ``RecordVideo`` writes real mp4 files
from a real env (read back with imageio), and the documented ``FlattenObservation`` ->
``NormalizeObservation`` chain works on the Dict observation."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

from meshmimic_envs.clips.kinematics import clip_from_qpos
from meshmimic_envs.robots import g1


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    from meshmimic_envs.scenes.scene import Scene, save_scene
    from meshmimic_envs.terrain import Terrain

    qpos = np.tile(g1.default_qpos(), (20, 1))
    qpos[:, 0] = 0.4 * np.arange(20) / 50.0
    clip = clip_from_qpos(qpos, 50, terrain_id="flat", source="synthetic test motion")
    scene = Scene(name="VideoFlat", terrain=Terrain(name="flat"), clip=clip, card={})
    return save_scene(scene, tmp_path_factory.mktemp("scenes") / "VideoFlat")


def test_record_video_writes_mp4s_of_a_real_env(scene_dir, tmp_path):
    # in a subprocess: EGL rendering, as tests/test_envs.py does
    code = textwrap.dedent(f"""
        import json, numpy as np
        from meshmimic_envs.envs.tracking import MeshMimicEnv
        from meshmimic_envs.envs.video import RecordVideo
        env = MeshMimicEnv(scene_dir={str(scene_dir)!r}, play=True, render_mode="rgb_array",
                           width=96, height=64)
        env = RecordVideo(env, {str(tmp_path / "videos")!r}, episode_trigger=lambda k: k != 1,
                          name_prefix="cb")
        first = []
        for episode in range(3):
            env.reset(seed=episode)
            if episode == 0:
                first.append(env.render())
            for t in range(6):
                env.step(np.full(29, 0.2 * (t % 2), np.float32))
                if episode == 0:
                    first.append(env.render())
        env.close()
        np.save({str(tmp_path / "first.npy")!r}, np.stack(first))
        print(json.dumps(env.video_paths))
    """)
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    run = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "moviepy" not in run.stderr.lower()
    import json

    import imageio.v2 as imageio

    paths = json.loads(run.stdout.strip().splitlines()[-1])
    videos = tmp_path / "videos"
    # episodes 0 and 2 recorded (trigger), each 1 reset frame + 6 step frames; no temp files left
    assert sorted(os.listdir(videos)) == ["cb-episode-0.mp4", "cb-episode-2.mp4"]
    assert paths == [str(videos / "cb-episode-0.mp4"), str(videos / "cb-episode-2.mp4")]
    reader = imageio.get_reader(videos / "cb-episode-0.mp4", format="FFMPEG")
    assert reader.get_meta_data()["fps"] == pytest.approx(50)
    frames = np.stack([f for f in reader])
    reader.close()
    rendered = np.load(tmp_path / "first.npy")
    assert frames.shape == rendered.shape == (7, 64, 96, 3)
    # the decoded video is the rendered frames up to H.264 loss
    err = np.abs(frames.astype(float) - rendered.astype(float)).mean(axis=(1, 2, 3))
    assert err.max() < 6.0, err
    assert rendered.std() > 5  # a real picture, not a blank frame


def test_record_video_refuses_an_env_without_images(scene_dir, tmp_path):
    from meshmimic_envs.envs.tracking import MeshMimicEnv
    from meshmimic_envs.envs.video import RecordVideo

    with pytest.raises(ValueError, match="incompatible with RecordVideo"):
        RecordVideo(MeshMimicEnv(scene_dir=scene_dir), tmp_path / "v")


def test_flatten_then_normalize_the_dict_observation(scene_dir):
    """``NormalizeObservation`` needs a Box: flatten the Dict first (docs/env.md)."""
    from gymnasium.wrappers import FilterObservation, FlattenObservation, NormalizeObservation

    from meshmimic_envs.envs.tracking import MeshMimicEnv

    base = MeshMimicEnv(scene_dir=scene_dir)
    p = base.observation_space["policy"].shape[0]
    q = base.observation_space["critic"].shape[0]
    # the whole Dict: Gymnasium flattens its keys in sorted order, critic then policy
    env = NormalizeObservation(FlattenObservation(base))
    assert env.observation_space.shape == (q + p,)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (q + p,) and np.all(np.isfinite(obs))
    # the actor's input only
    env = NormalizeObservation(FlattenObservation(FilterObservation(base, ["policy"])))
    assert env.observation_space.shape == (p,)
    env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(29, np.float32))
    assert obs.shape == (p,) and np.all(np.isfinite(obs))
    assert isinstance(env.observation_space, gym.spaces.Box)
