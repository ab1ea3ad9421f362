"""The one-frame jump check (``retarget.jumps``, issue 20) on the committed CB1 clip and on smooth
motions: it must flag CB1's 16 cm pelvis step where the right foot's hold ends (frame 110) and stay
quiet on a walk, a run and a minimum-jerk foot step at 50 and 30 Hz."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.retarget.jumps import JUMP_BODIES, clip_jumps, jump_warnings

REPO = Path(__file__).resolve().parents[1]


def _smooth(fps: float, seconds: float = 4.0, speed: float = 1.2) -> np.ndarray:
    """(T, 5, 3) pelvis + feet + hands of a smooth gait: the pelvis at ``speed`` with a 2 cm bob,
    each foot stepping 2 x 0.3 s strides of minimum-jerk profile (peak speed 1.875 x mean), the
    hands swinging 15 cm at 1 Hz."""
    t = np.arange(int(seconds * fps)) / fps
    out = np.zeros((len(t), 5, 3))
    out[:, 0] = np.stack([speed * t, 0 * t, 0.75 + 0.02 * np.sin(2 * np.pi * 2 * t)], -1)
    period = 1.0  # s: each foot swings 0.5 s of it, the other 0.5 s stands
    stride = speed * period
    for e, phase in enumerate((0.0, 0.5)):
        k = np.floor((t - phase) / period)
        s = np.clip(((t - phase) - k * period) / 0.5, 0, 1)
        mj = 10 * s**3 - 15 * s**4 + 6 * s**5
        out[:, 1 + e, 0] = (k + mj) * stride
        out[:, 1 + e, 2] = 0.05 + 0.08 * np.sin(np.pi * s)
        out[:, 1 + e, 1] = 0.1 * (1 - 2 * e)
        swing = 0.15 * np.sin(2 * np.pi * t + np.pi * e)
        out[:, 3 + e] = out[:, 0] + np.stack([swing, 0 * t + 0.2 - 0.4 * e, 0 * t], -1)
    return out


def test_committed_cb1_clip_is_flagged_where_the_right_foot_hold_ends():
    clip = Clip.load(REPO / "datasets" / "CB1" / "clip.npz")
    jumps = clip_jumps(clip.body_pos_w, clip.body_names, clip.fps)
    pelvis, right = jumps["bodies"]["pelvis"], jumps["bodies"]["right_ankle_roll_link"]
    # the pelvis moves 16.2 cm between frames 109 and 110 (8 m/s), a median frame 0.6 cm
    assert pelvis["step_max_frame"] == 110 and pelvis["step_max_m"] > 0.15
    assert pelvis["step_median_m"] < 0.01 and 110 in pelvis["jump_frames"]
    assert right["step_max_frame"] == 110 and 110 in right["jump_frames"]
    # the right foot's contact label ends there: held at 108, released at 109
    right_c = clip.contacts[:, list(clip.contact_names).index("right_foot")]
    assert right_c[108] and not right_c[109:112].any()
    lines = jump_warnings(jumps)
    assert any(line.startswith("the clip jumps: the pelvis's") for line in lines)


@pytest.mark.parametrize(
    "which",
    [
        pytest.param(
            "CB1",
            marks=pytest.mark.xfail(
                strict=True,
                reason="issue 20: the committed CB1 clip jumps where stance holds end (frame "
                "110: pelvis 16.2 cm in one frame); passes once CB1 is rebuilt with the fix",
            ),
        ),
        "smooth",
    ],
)
def test_clip_has_no_one_frame_jump(which):
    if which == "CB1":
        clip = Clip.load(REPO / "datasets" / "CB1" / "clip.npz")
        pos, names, fps = clip.body_pos_w, clip.body_names, clip.fps
    else:
        pos, names, fps = _smooth(50.0), JUMP_BODIES, 50.0
    jumps = clip_jumps(pos, names, fps)
    assert jumps["jump_frames"] == [], jump_warnings(jumps)


@pytest.mark.parametrize("fps", [50.0, 30.0])
def test_smooth_motions_pass_and_an_injected_step_is_found(fps):
    # a run at 3.1 m/s (JB2's median pelvis speed): 6.2 cm a frame at 50 Hz, not a jump
    for speed in (1.2, 3.1):
        pos = _smooth(fps, speed=speed)
        jumps = clip_jumps(pos, JUMP_BODIES, fps)
        assert jumps["jump_frames"] == [], jump_warnings(jumps)
        assert jump_warnings(jumps) == []
    assert jumps["bodies"]["pelvis"]["speed_max_mps"] > 3.0
    # the pelvis rises 15 cm and the right foot 30 cm between frames 40 and 41 and stay up: CB1's
    # defect (the foot's bound is 5 m/s in a 50 Hz frame, 8.3 m/s in a 30 Hz one)
    pos = _smooth(fps)
    pos[41:, 0, 2] += 0.15
    pos[41:, 2, 2] += 0.30
    jumps = clip_jumps(pos, JUMP_BODIES, fps)
    assert jumps["bodies"]["pelvis"]["jump_frames"] == [41, 42]  # the step in, and out of it
    assert jumps["bodies"]["pelvis"]["step_max_frame"] == 41
    assert jumps["bodies"]["right_ankle_roll_link"]["jump_frames"][0] == 41
    assert jumps["bodies"]["left_ankle_roll_link"]["jump_frames"] == []
    assert len(jump_warnings(jumps)) == 2


def test_base_accel_limit_is_on_for_new_retargets_and_pinned_off_in_the_committed_recipes():
    from meshmimic_envs.errors import InvalidConfig
    from meshmimic_envs.retarget import RetargetCfg
    from meshmimic_envs.scenes.recipes import SCENES, card_retarget

    assert RetargetCfg().base_accel_limit == 50.0
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(InvalidConfig, match="base_accel_limit"):
            RetargetCfg(base_accel_limit=bad)
    for name, recipe in SCENES.items():
        assert recipe.retarget["base_accel_limit"] is None, name
        assert "base_accel_limit" not in recipe.card()["retarget"], name  # the card as committed
    assert card_retarget({"base_accel_limit": 50.0, "x": 1}) == {"base_accel_limit": 50.0, "x": 1}
    assert card_retarget({"base_accel_limit": None, "x": 1}) == {"x": 1}


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["CB1", "CB2"])
def test_base_accel_limit_removes_the_pelvis_jumps(scene, tmp_path):
    """CB1 / CB2 rebuilt with the bound on (~40 / 15 s): no pelvis jump frame is left (the
    committed clips: 10 / 8); the feet's release is the next step (docs/retarget.md)."""
    from dataclasses import replace

    from meshmimic_envs.scenes.build import build_scene
    from meshmimic_envs.scenes.recipes import scene_recipe

    recipe = scene_recipe(scene)
    recipe = replace(recipe, retarget={**recipe.retarget, "base_accel_limit": 50.0})
    clip = Clip.load(build_scene(recipe, out_root=tmp_path) / "clip.npz")
    jumps = clip_jumps(clip.body_pos_w, clip.body_names, clip.fps)
    assert jumps["bodies"]["pelvis"]["jump_frames"] == []
    assert jumps["bodies"]["pelvis"]["speed_change_max_mps"] < 2.0
