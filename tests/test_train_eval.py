"""Issue 16's evaluation and training tools on the real env and the committed Walk1 bundle: start
frames and seeded random starts, bundle evaluation (a known answer: the committed Walk1 policy
walks to the clip's end from frame 50 and falls at frame 56 from frame 0), the warm start from a
bundle (its actor acts as the ONNX graph), the multi-scene batched env, the results schema."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import meshmimic_envs  # noqa: F401  (registers the ids)
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.scenes import list_scenes
from meshmimic_envs.train.evaluate import (
    check_start_frames,
    evaluate,
    evaluate_bundle,
    random_start_frames,
    summarize,
)
from meshmimic_envs.train.results import (
    InvalidResults,
    append_rows,
    check_row,
    leaderboard,
    load_results,
    write_results,
)

ROOT = Path(__file__).resolve().parents[1]
WALK1_BUNDLE = ROOT / "assets" / "policies" / "walk1-nostateest"
HAVE_WALK1 = "Walk1" in list_scenes() and (WALK1_BUNDLE / "policy.onnx").is_file()
needs_walk1 = pytest.mark.skipif(not HAVE_WALK1, reason="Walk1 scene or bundle missing")
RESIDUAL = {"gentle": True, "action_offset": "reference"}


# ------------------------------------------------------------------ start frames
def test_random_start_frames_are_distinct_seeded_and_inside_the_clip():
    a = random_start_frames(100, 10, seed=3)
    assert a == random_start_frames(100, 10, seed=3)  # seeded
    assert a != random_start_frames(100, 10, seed=4)
    assert len(set(a)) == 10 and a == sorted(a)
    assert min(a) >= 1 and max(a) <= 98  # frame 0 is the fixed start; T-1 cannot start
    assert random_start_frames(5, 10) == [1, 2, 3]  # all there are
    assert random_start_frames(100, 0) == []
    with pytest.raises(InvalidConfig, match="random_starts must be >= 0"):
        random_start_frames(100, -1)


def test_check_start_frames_names_the_bad_frame():
    assert check_start_frames([0, 98], 100) == [0, 98]
    with pytest.raises(InvalidConfig, match=r"start frame 99 is outside \[0, 98\]"):
        check_start_frames([0, 99], 100)


def test_summary_splits_frame0_and_random_starts():
    def row(start, length, success, random):
        return {
            "start_frame": start,
            "fall_frame": None if success else start + length,
            "success": float(success),
            "random_start": random,
            "mpkpe_mm": 50.0,
            "torso_pos_error_mm": 40.0,
            "ee_pos_error_mm": 60.0,
            "episode_length": length,
            "return": 1.0,
            "tracking_reward": 2.0,
        }

    rows = [row(0, 56, False, False), row(50, 550, True, True), row(300, 30, False, True)]
    s = summarize(rows)
    assert s["frame0"] == {
        "episodes": 1,
        "success_rate": 0.0,
        "episode_length": 56.0,
        "fall_frame": 56,
        "mpkpe_mm": 50.0,
    }
    rs = s["random_starts"]
    assert rs["episodes"] == 2 and rs["success_rate"] == 0.5 and rs["start_frames"] == [50, 300]
    assert rs["episode_length"] == 290.0 and rs["median_episode_length"] == 290.0


# ------------------------------------------------------------------ bundle evaluation
@needs_walk1
def test_committed_walk1_bundle_known_answer(tmp_path):
    """docs/training.md: in play mode the committed policy falls at step 56 from frame 0 and walks
    to the clip's end from frame 50 (550 steps)."""
    result = evaluate_bundle(WALK1_BUNDLE, start_frames=[0, 50], out=tmp_path)
    rows = result["per_episode"]
    assert [r["start_frame"] for r in rows] == [0, 50]
    assert rows[0]["success"] == 0.0 and rows[0]["fall_frame"] == 56
    assert rows[1]["success"] == 1.0 and rows[1]["fall_frame"] is None
    assert rows[1]["episode_length"] == 600 - 50  # 601 frames: the last step reaches frame 600
    assert result["frame0"]["fall_frame"] == 56
    assert len(result["clip_sha256"]) == 64
    saved = json.loads((tmp_path / "eval.json").read_text())
    assert saved["per_episode"][1]["episode_length"] == 550
    assert "frame 0: fell at" in (tmp_path / "eval.md").read_text()


@needs_walk1
def test_bundle_random_starts_are_the_seeded_frames(tmp_path):
    result = evaluate_bundle(WALK1_BUNDLE, random_starts=2, seed=5, start_frames=[590])
    frames = [r["start_frame"] for r in result["per_episode"]]
    assert frames == [590, *random_start_frames(601, 2, seed=5)]
    assert [r["random_start"] for r in result["per_episode"]] == [False, True, True]
    with pytest.raises(InvalidConfig, match="outside"):
        evaluate_bundle(WALK1_BUNDLE, start_frames=[600])


# ------------------------------------------------------------------ warm start from a bundle
@needs_walk1
def test_init_from_bundle_acts_as_the_onnx_graph(tmp_path):
    """The warm-started SB3 run, evaluated by `evaluate` (its own VecNormalize, residual env),
    retraces the bundle step for step: same fall frame from frame 0 and the same MPKPE."""
    from meshmimic_envs.train.config import PPOCfg, TrainCfg
    from meshmimic_envs.train.warmstart import init_from_bundle

    cfg = TrainCfg(
        scenes=("Walk1",),
        state_estimation=False,
        env_kwargs=RESIDUAL,
        ppo=PPOCfg(log_std_init=-1.2),
        out=str(tmp_path / "run"),
    )
    ws = init_from_bundle(WALK1_BUNDLE, cfg, tmp_path / "ws")
    assert {p.name for p in ws.iterdir()} == {"model.zip", "vecnormalize.pkl", "config.json"}
    ours = evaluate(ws, episodes=1, out=tmp_path / "ev")
    theirs = evaluate_bundle(WALK1_BUNDLE)
    assert ours["per_episode"][0]["fall_frame"] == theirs["per_episode"][0]["fall_frame"] == 56
    assert ours["mpkpe_mm"] == pytest.approx(theirs["mpkpe_mm"], rel=1e-4)
    bad = TrainCfg(scenes=("Walk1",), state_estimation=False, out=str(tmp_path / "r2"))
    with pytest.raises(InvalidConfig, match="residual"):
        init_from_bundle(WALK1_BUNDLE, bad, tmp_path / "ws2")  # default-relative actions
    wrong = TrainCfg(scenes=("Walk1",), env_kwargs=RESIDUAL, out=str(tmp_path / "r3"))
    with pytest.raises(InvalidConfig, match="policy_net.0.weight has shape"):
        init_from_bundle(WALK1_BUNDLE, wrong, tmp_path / "ws3")  # 740 inputs, not 734


# ------------------------------------------------------------------ multi-scene batched env
def test_multi_scene_vector_env_deals_robots_to_scenes():
    scenes = [s for s in ("Walk1", "CB2") if s in list_scenes()]
    if len(scenes) < 2:
        pytest.skip("needs the Walk1 and CB2 scenes")
    from meshmimic_envs.train.multiclip import multi_scene_vector_env

    env = multi_scene_vector_env([{"scene": s} for s in scenes], 4, threads=1)
    try:
        assert [e.cfg.scene for e in env.envs] == ["Walk1", "CB2", "Walk1", "CB2"]
        obs, _ = env.reset(seed=0)
        assert obs["policy"].shape == (4, env.single_observation_space["policy"].shape[0])
        out = env.step_robots(np.zeros((4, 29)))
        assert out[1].shape == (4,)
    finally:
        env.close()
    with pytest.raises(InvalidConfig, match="must be >= the number of scenes"):
        multi_scene_vector_env([{"scene": s} for s in scenes], 1)


# ------------------------------------------------------------------ results schema
def _row(**kw):
    row = {
        "scene": "Walk1",
        "env_id": "MeshMimic-Walk1-v0",
        "algo": "ppo",
        "seed": 0,
        "samples": 20000,
        "success_frame0": 0.0,
        "episode_length_frame0": 40,
        "success_random_starts": 0.1,
        "episode_length_random_starts": 30.0,
    }
    row.update(kw)
    return row


def test_results_round_trip_and_leaderboard(tmp_path):
    path = tmp_path / "results.json"
    write_results(path, [_row(seed=0), _row(seed=1, episode_length_random_starts=50.0)])
    append_rows(path, [_row(algo="mine", seed=0, episode_length_random_starts=90.0)])
    rows = load_results(path)
    assert [r["algo"] for r in rows] == ["ppo", "ppo", "mine"]
    table = leaderboard(rows)
    lines = table.splitlines()
    assert lines[2].startswith("| Walk1 | MeshMimic-Walk1-v0 | mine | 20,000 | 0 |")  # best first
    assert "| ppo | 20,000 | 0,1 |" in lines[3]
    assert "40 ± 10" in lines[3]  # steps from random starts: mean 40, std 10 over the two seeds


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"samples": 0}, "'samples' must be >= 1"),
        ({"seed": "0"}, "field 'seed' must be int"),
        ({"success_frame0": 1.5}, r"must be in \[0, 1\]"),
        ({"colour": "red"}, "unknown field 'colour'; valid fields: scene"),
        ({"mpkpe_mm": float("nan")}, "must be finite"),
        ({"seed": True}, "field 'seed' must be int"),
    ],
)
def test_results_rows_are_validated(change, message):
    with pytest.raises(InvalidResults, match=message):
        check_row(_row(**change), "results.json: rows[0]")


def test_results_file_errors_name_the_file(tmp_path):
    path = tmp_path / "r.json"
    with pytest.raises(InvalidResults, match="no such results file"):
        load_results(path)
    path.write_text(json.dumps({"schema": "meshmimic-bench-results", "schema_version": 9}))
    with pytest.raises(InvalidResults, match="schema_version 9; readable versions: 1"):
        load_results(path)
    path.write_text(json.dumps({"rows": []}))
    with pytest.raises(InvalidResults, match="r.json: expected a JSON object"):
        load_results(path)
    row = _row()
    del row["algo"]
    path.write_text(
        json.dumps({"schema": "meshmimic-bench-results", "schema_version": 1, "rows": [row]})
    )
    with pytest.raises(InvalidResults, match=r"rows\[0\]: missing required field 'algo'"):
        load_results(path)
