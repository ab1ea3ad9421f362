"""The README's main job (``meshmimic demo``): its picture and videos are written and readable."""

import imageio.v2 as imageio
import numpy as np

from meshmimic_envs import demo


def test_picture_of_real_climb_and_g1(tmp_path):
    out = demo.picture_climb_and_g1(1, tmp_path / "climb_and_g1.png")
    img = imageio.imread(out["picture"])
    assert img.ndim == 3 and img.shape[0] > 500 and img.std() > 10  # a drawn figure, not blank
    assert out["frames"] == 2423 and 1.4 < out["human_height_m"] < 1.9


def test_reference_and_rollout_videos(tmp_path):
    out = demo.rollout_video("Walk1", tmp_path, stride=10, max_seconds=1.0)
    for key in ("reference_video", "rollout_video"):
        frames = imageio.mimread(out[key])
        assert len(frames) >= 2 and np.asarray(frames[0]).std() > 5
    assert (tmp_path / "Walk1_reward.png").is_file()
    assert 1 <= out["rollout_steps"] <= 50 and np.isfinite(out["mean_reward"])
