"""Robot feet resting where the human stands (issue 20: CB2's clip floated 7-21 cm above the floor
for its first 1.4 s while every other metric read perfect)."""

from __future__ import annotations

import numpy as np
import pytest

from meshmimic_envs.clips.kinematics import qpos_from_clip
from meshmimic_envs.retarget.metrics import (
    HOVER_DISTANCE,
    HOVER_FRACTION,
    contact_warnings,
    robot_stance,
    scene_model,
    standing_metrics,
)
from meshmimic_envs.scenes.build import build_scene, recipe_human_standing
from meshmimic_envs.scenes.recipes import SCENES
from meshmimic_envs.scenes.scene import load_scene


def test_standing_metrics_known_answer():
    # 10 frames at 50 Hz; the left foot stands on frames 0-7, the right on 0-3
    standing = np.zeros((10, 2), dtype=bool)
    standing[:8, 0] = standing[:4, 1] = True
    clearance = np.zeros((10, 2))
    clearance[2:5, 0] = 0.05  # three hovering left foot-frames, 5 cm up
    clearance[:, 1] = 0.001
    m = standing_metrics(clearance, standing, 50.0)
    assert m["standing_foot_frames"] == 12
    assert m["hover_fraction"] == pytest.approx(3 / 12)
    assert m["hover_frames"] == [2, 4] and m["hover_longest_s"] == pytest.approx(3 / 50)
    assert m["sole_height_median_cm"] == pytest.approx(0.1)  # 5 zeros, 4 x 1 mm, 3 x 5 cm
    none = standing_metrics(clearance, np.zeros((10, 2), dtype=bool), 50.0)
    assert none["hover_fraction"] is None and none["standing_foot_frames"] == 0


@pytest.fixture(scope="module")
def cb2():
    scene = load_scene("CB2")
    model = scene_model(scene.terrain, collision_dir=scene.collision_dir)
    return scene, model, recipe_human_standing(SCENES["CB2"])


def test_cb2_feet_rest_on_the_terrain_where_the_human_stands(cb2):
    """The committed clip (the clip before issue 20's standing fix: 23.8 % of the standing
    foot-frames more than 2 cm up, both feet 14-21 cm over frames 0-68)."""
    scene, model, standing = cb2
    qpos = qpos_from_clip(scene.clip)
    rep = robot_stance(qpos, scene.clip.fps, model)
    assert len(standing) == len(qpos) and standing.sum() > 200
    m = standing_metrics(rep["clearance"], standing, scene.clip.fps)
    assert m["hover_fraction"] <= HOVER_FRACTION, m
    assert m["sole_height_median_cm"] < 0.5
    # the env starts from frame 0: both feet stand on the floor there
    assert np.all(rep["clearance"][0] < 0.005), rep["clearance"][0]
    assert scene.card["metrics"]["warnings"] == []
    assert scene.card["metrics"]["standing"]["hover_fraction"] <= HOVER_FRACTION


def test_a_floating_clip_is_reported_loudly(cb2):
    scene, model, standing = cb2
    qpos = qpos_from_clip(scene.clip)
    qpos[:, 2] += 0.05  # the whole clip 5 cm up
    rep = robot_stance(qpos, scene.clip.fps, model)
    m = standing_metrics(rep["clearance"], standing, scene.clip.fps)
    assert m["hover_fraction"] > 0.99 and m["sole_height_median_cm"] >= HOVER_DISTANCE * 100
    # contact_warnings needs the human keypoints only for its still-feet test: a still toe
    keypoints = np.zeros((len(qpos), 17, 3))
    labels = np.ones((len(qpos), 4), dtype=bool)
    lines = contact_warnings(keypoints, scene.clip.fps, labels, {"standing": m})
    assert any("hover more than 2 cm" in line and "the clip floats" in line for line in lines)


@pytest.mark.slow
def test_cb2_with_the_old_settings_builds_loudly(tmp_path, capsys):
    """CB2's recipe before the fix (no sole offset, human labels only, no standing pull): the
    build lists the hover warning in its card and prints it."""
    from dataclasses import replace

    from meshmimic_envs.scenes.recipes import _BEFORE_ISSUE_20

    old = replace(SCENES["CB2"], retarget={**_BEFORE_ISSUE_20, "anchor_onto_surface": True})
    folder = build_scene(old, out_root=tmp_path)
    card = load_scene(folder).card["metrics"]
    assert card["standing"]["hover_fraction"] > 0.2
    assert any("hover" in w for w in card["warnings"])
    assert "meshmimic build-scene CB2: WARNING: the robot's feet hover" in capsys.readouterr().err
