"""The README's main job (``meshmimic demo``): its picture and videos are written and readable, and
the committed Walk1 policy walks in the env."""

import imageio.v2 as imageio
import numpy as np
import pytest

from meshmimic_envs import demo


def test_picture_of_real_climb_and_g1(tmp_path):
    out = demo.picture_climb_and_g1(1, tmp_path / "climb_and_g1.png")
    img = imageio.imread(out["picture"])
    assert img.ndim == 3 and img.shape[0] > 500 and img.std() > 10  # a drawn figure, not blank
    assert out["frames"] == 2423 and 1.4 < out["human_height_m"] < 1.9


@pytest.mark.skipif(not demo.DEFAULT_POLICY.is_dir(), reason="no committed Walk1 bundle")
def test_walk1_policy_rollout_walks(tmp_path):
    out = demo.policy_rollout(demo.DEFAULT_POLICY, tmp_path, seconds=1.0, stride=10)
    assert out["env_id"] == "MeshMimic-Walk1-NoStateEst-v0"
    assert out["start_frame"] == 0  # the default: the clip's start, the paper's setting
    assert out["steps"] == 50 and not out["fell"] and out["end_frame"] == 50
    assert 0.8 < out["walked_m"] < 2.0  # Walk1 walks at about 1.25 m/s
    frames = imageio.mimread(out["policy_video"])
    assert len(frames) == 6 and np.asarray(frames[0]).std() > 5
    assert frames[0].shape == (demo.VIDEO_SIZE[1], demo.VIDEO_SIZE[0], 3)
    assert (tmp_path / "Walk1_reward.png").is_file() and np.isfinite(out["mean_reward"])


def test_reference_video(tmp_path):
    out = demo.reference_video("Walk1", tmp_path, stride=10, max_seconds=1.0)
    frames = imageio.mimread(out["reference_video"])
    assert len(frames) == out["frames"] == 5 and np.asarray(frames[0]).std() > 5
