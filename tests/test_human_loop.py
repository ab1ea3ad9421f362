"""Gait looping: known-answer cycles, continuous seams, the real CMU walk looped."""

import numpy as np
import pytest

from meshmimic_envs.errors import InvalidMotion
from meshmimic_envs.human import HumanMotion
from meshmimic_envs.motions.loop import find_cycle, loop_motion


def _periodic_walk(period_s=1.0, fps=100.0, seconds=1.6, speed=1.2):
    """Three joints: a pelvis moving forward at ``speed`` and two feet swinging with the period."""
    t = np.arange(int(seconds * fps)) / fps
    pelvis = np.stack([speed * t, 0 * t, 0.9 + 0 * t], axis=1)
    phase = 2 * np.pi * t / period_s
    left = pelvis + np.stack([0.3 * np.sin(phase), 0.1 + 0 * t, -0.8 + 0.05 * np.cos(phase)], 1)
    right = pelvis + np.stack([-0.3 * np.sin(phase), -0.1 + 0 * t, -0.8 - 0.05 * np.cos(phase)], 1)
    pos = np.stack([pelvis, left, right], axis=1)
    return HumanMotion(("pelvis", "l", "r"), pos, fps, parts={"pelvis": "pelvis"})


def test_find_cycle_recovers_the_period_and_displacement():
    m = _periodic_walk(period_s=1.0, fps=100.0, speed=1.2)
    cycle = find_cycle(m)
    assert cycle.length == 100
    np.testing.assert_allclose(cycle.displacement, [1.2, 0.0, 0.0], atol=1e-9)
    assert cycle.mismatch < 1e-9


def test_loop_of_an_exactly_periodic_motion_is_the_motion_continued():
    m = _periodic_walk(period_s=1.0, fps=100.0, speed=1.2, seconds=1.6)
    looped, _ = loop_motion(m, 5.0)
    assert looped.num_frames == 501
    longer = _periodic_walk(period_s=1.0, fps=100.0, speed=1.2, seconds=5.01)
    np.testing.assert_allclose(looped.positions, longer.positions[:501], atol=1e-9)


def test_seam_is_continuous_when_the_cycle_does_not_close():
    m = _periodic_walk(period_s=1.03, fps=100.0, speed=1.2)  # no integer period
    looped, cycle = loop_motion(m, 6.0)
    step = np.linalg.norm(np.diff(looped.positions, axis=0), axis=-1)
    step_src = np.linalg.norm(np.diff(m.positions, axis=0), axis=-1)
    # no jump at any seam: the largest frame-to-frame motion grows by at most the spread mismatch
    assert step.max() <= step_src.max() + 2 * cycle.mismatch / cycle.length + 1e-9
    assert "looped" in looped.source


def test_too_short_or_bad_duration_is_rejected():
    m = _periodic_walk(seconds=0.5)
    with pytest.raises(InvalidMotion, match="hold no cycle"):
        loop_motion(m, 5.0)
    with pytest.raises(InvalidMotion, match="duration must be > 0"):
        loop_motion(_periodic_walk(), float("nan"))


def test_real_cmu_walk_loops_into_a_straight_level_walk():
    from meshmimic_envs.assets import cmu_dir
    from meshmimic_envs.human.bvh import load_bvh

    try:
        path = cmu_dir() / "cmu_07_01_walk_30fps.bvh"
    except Exception as exc:  # noqa: BLE001 - no CMU clips on this machine
        pytest.skip(f"CMU clips unavailable: {exc}")
    if not path.is_file():
        pytest.skip(f"{path} missing")
    walk = load_bvh(path).resample(120.0)
    looped, cycle = loop_motion(walk, 12.0)
    assert 0.9 < cycle.length / 120.0 < 1.25  # one gait cycle of a normal walk
    assert cycle.mismatch < 0.05
    pelvis = looped.part("pelvis")
    speed = np.linalg.norm(pelvis[-1, :2] - pelvis[0, :2]) / looped.duration
    assert 1.2 < speed < 1.5  # the README's 1.33 m/s
    assert np.ptp(pelvis[:, 2]) < 0.1  # level
