"""LeRobot v3.0 export: layout, round trips, stats, rollouts, append/overwrite safety, videos,
CLI."""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow.parquet as pq
import pytest

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.clips.kinematics import clip_from_qpos
from meshmimic_envs.errors import InvalidClip, InvalidConfig, InvalidDataset
from meshmimic_envs.export import (
    DatasetCard,
    DatasetExists,
    EpisodeData,
    aggregate_stats,
    export_clip,
    export_lerobot,
    export_rollouts,
    feature_stats,
    load_lerobot,
)
from meshmimic_envs.export.clip_dataset import clip_state_names
from meshmimic_envs.robots import g1

os.environ.setdefault("OMP_NUM_THREADS", "1")


def walking_qpos(t_len: int, phase: float = 0.0) -> np.ndarray:
    """A G1 ``qpos`` (T, 36): the default stance moving forward at 0.5 m/s with swinging knees and
    hips."""
    qpos = np.tile(g1.default_qpos(), (t_len, 1))
    s = np.sin(np.linspace(0, 2 * np.pi, t_len) + phase)
    qpos[:, 0] = 0.5 * np.arange(t_len) / 50.0
    for side, sign in (("left", 1.0), ("right", -1.0)):
        qpos[:, 7 + g1.joint_index(f"{side}_knee_joint")] += 0.3 * sign * s
        qpos[:, 7 + g1.joint_index(f"{side}_hip_pitch_joint")] -= 0.2 * sign * s
    return qpos


@pytest.fixture(scope="module")
def clip() -> Clip:
    t_len = 30
    contacts = np.zeros((t_len, len(g1.CONTACT_NAMES)), dtype=bool)
    contacts[: t_len // 2, 0] = True
    contacts[t_len // 2 :, 1] = True
    return clip_from_qpos(
        walking_qpos(t_len),
        50,
        contacts=contacts,
        terrain_id="CB2-terrain",
        source="synthetic test motion",
    )


@pytest.fixture(scope="module")
def clip2(clip) -> Clip:
    return clip_from_qpos(
        walking_qpos(20, phase=1.0), 50, terrain_id="other-terrain", source="synthetic 2"
    )


def tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


class TinyTrackEnv(gym.Env):
    """A real (tiny) Gymnasium env with the MeshMimic API: x' = x + 0.1 a; reward -|x|^2; fails at
    |x| > 1."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self, *, dim: int = 2, with_attrs: bool = True, render_mode: str | None = None, horizon=15
    ):
        self.dim, self.horizon, self.render_mode = dim, horizon, render_mode
        self.observation_space = gym.spaces.Dict(
            {
                "policy": gym.spaces.Box(-np.inf, np.inf, (dim + 1,), np.float32),
                "critic": gym.spaces.Box(-np.inf, np.inf, (dim + 2,), np.float32),
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (dim,), np.float32)
        if with_attrs:
            self.default_joint_pos = np.linspace(0.1, 0.2, dim)
            self.action_scale = np.full(dim, 0.5)
            self.observation_structure = {
                "policy": {"x": slice(0, dim), "phase": slice(dim, dim + 1)}
            }
        self.dt = 0.02

    def _obs(self):
        phase = np.array([self.t / self.horizon])
        return {
            "policy": np.concatenate([self.x, phase]).astype(np.float32),
            "critic": np.concatenate([self.x, phase, [np.sum(self.x**2)]]).astype(np.float32),
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = self.np_random.uniform(-0.5, 0.5, self.dim), 0
        return self._obs(), {}

    def step(self, action):
        self.x = self.x + 0.1 * np.clip(action, -1, 1)
        self.t += 1
        reward = -float(np.sum(self.x**2))
        return self._obs(), reward, bool(np.any(np.abs(self.x) > 1.0)), self.t >= self.horizon, {}

    def render(self):
        img = np.zeros((16, 24, 3), dtype=np.uint8)
        img[..., 0] = np.uint8(min(255, 40 * self.t))
        img[..., 1] = 128
        return img


def push_policy(obs):
    """Pushes x away from 0 when x[0] > 0 (those episodes fail early), else holds still."""
    x = obs["policy"][:-1]
    return np.sign(x) * 1.5 * (x[0] > 0)  # beyond the action bounds on purpose: the env clips


# --- layout and round trips ----------------------------------------------------------------------


def test_clip_dataset_layout_and_round_trip(clip, tmp_path):
    obj = tmp_path / "terrain.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    card = DatasetCard(
        title="CB2 test",
        scene="CB2",
        source="CMU mocap",
        licence="cc-by-4.0",
        terrain_id=clip.terrain_id,
    )
    root = export_clip(clip, tmp_path / "ds", scene="CB2", card=card, terrain_mesh=obj)
    for rel in (
        "meta/info.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
        "meta/stats.json",
        "README.md",
        "meta/terrain/terrain.obj",
    ):
        assert (root / rel).is_file(), rel
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "unitree_g1_29dof"
    assert info["fps"] == 50 and info["total_episodes"] == 1 and info["total_frames"] == 30
    assert (
        info["total_tasks"] == 1
        and info["splits"] == {"train": "0:1"}
        and info["chunks_size"] == 1000
    )
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["features"]["observation.state"]["shape"] == [65]
    assert info["features"]["observation.state"]["names"] == list(clip_state_names(clip))
    assert info["features"]["timestamp"] == {"dtype": "float32", "shape": [1], "names": None}

    data = load_lerobot(root)
    ep = data.episode(0)
    pelvis = clip.body_index("pelvis")
    state = np.concatenate(
        [clip.joint_pos, clip.joint_vel, clip.body_pos_w[:, pelvis], clip.body_quat_w[:, pelvis]],
        axis=1,
    )
    np.testing.assert_allclose(ep["observation.state"], state.astype(np.float32))
    np.testing.assert_array_equal(ep["observation.contacts"], clip.contacts)
    np.testing.assert_allclose(ep["action"], clip.joint_pos.astype(np.float32))
    np.testing.assert_allclose(
        ep["observation.body_pos_w"].reshape(30, -1, 3), clip.body_pos_w, atol=1e-6
    )
    np.testing.assert_allclose(ep["timestamp"][:, 0], np.arange(30) / 50, atol=1e-6)
    np.testing.assert_array_equal(ep["index"][:, 0], np.arange(30))
    assert "CB2-terrain" in data.task(0) and data.tasks == (data.task(0),)
    assert data.episode_info(0)["meshmimic/terrain_id"] == "CB2-terrain"
    readme = (root / "README.md").read_text()
    assert (
        "license: cc-by-4.0" in readme
        and "meta/terrain/terrain.obj" in readme
        and "CMU mocap" in readme
    )
    # scalar index columns and fixed-size list vectors, as the official loader's features expect
    schema = pq.read_schema(root / "data/chunk-000/file-000.parquet")
    state_type = schema.field("observation.state").type
    assert state_type.list_size == 65 and str(state_type.value_type) == "float"
    assert str(schema.field("frame_index").type) == "int64"


def test_tasks_parquet_has_pandas_index_metadata(clip, tmp_path):
    root = export_clip(clip, tmp_path / "ds")
    table = pq.read_table(root / "meta/tasks.parquet")
    meta = json.loads(table.schema.metadata[b"pandas"])
    assert meta["index_columns"] == ["task"]
    assert table.column("task").to_pylist() == [load_lerobot(root).task(0)]
    assert table.column("task_index").to_pylist() == [0]


def test_stats_match_numpy_and_aggregate_exactly(clip, clip2, tmp_path):
    root = export_clip(clip, tmp_path / "ds")
    export_clip(clip2, root, mode="append")
    data = load_lerobot(root)
    state = data.column("observation.state").astype(np.float64)
    stats = data.stats["observation.state"]
    np.testing.assert_allclose(stats["min"], state.min(0), atol=1e-6)
    np.testing.assert_allclose(stats["max"], state.max(0), atol=1e-6)
    np.testing.assert_allclose(stats["mean"], state.mean(0), atol=1e-6)
    np.testing.assert_allclose(
        stats["std"], state.std(0), atol=1e-6
    )  # pooled std of 2 episodes is exact
    assert stats["count"].tolist() == [50]
    per_ep = data.episodes.column("stats/observation.state/q50").to_pylist()
    np.testing.assert_allclose(
        per_ep[1], np.median(data.episode(1)["observation.state"], axis=0), atol=1e-6
    )
    # known answer: [0, 2] and [4] -> mean 2, population std sqrt(8/3)
    s = aggregate_stats([feature_stats(np.array([[0.0], [2.0]])), feature_stats(np.array([[4.0]]))])
    np.testing.assert_allclose(
        [s["mean"][0], s["std"][0], s["min"][0], s["max"][0]], [2.0, np.sqrt(8 / 3), 0.0, 4.0]
    )


def test_feature_stats_equal_numpy():
    from meshmimic_envs.export.features import QUANTILE_KEYS, QUANTILES

    x = np.random.default_rng(1).normal(size=(37, 5))
    s = feature_stats(x)
    np.testing.assert_allclose(
        np.stack([s[k] for k in QUANTILE_KEYS]), np.quantile(x, QUANTILES, 0)
    )
    np.testing.assert_allclose(s["std"], x.std(0))
    np.testing.assert_allclose([s["min"], s["max"], s["mean"]], [x.min(0), x.max(0), x.mean(0)])
    assert s["count"].tolist() == [37]
    video = feature_stats(np.full((2, 4, 4, 3), 51, dtype=np.uint8), video=True)
    assert video["mean"].shape == (3, 1, 1) and np.allclose(video["mean"], 0.2)


# --- rollouts ------------------------------------------------------------------------------------


def test_rollouts_record_obs_pd_targets_rewards_and_done(tmp_path):
    env = TinyTrackEnv()
    root = export_rollouts(env, 4, tmp_path / "ds", policy=push_policy, seed=3)
    data = load_lerobot(root)
    assert data.num_episodes == 4 and data.fps == 50
    assert data.features["observation.state"].names == ("x.0", "x.1", "phase.0")
    replay = TinyTrackEnv()
    lengths = []
    for i in range(4):
        ep = data.episode(i)
        obs, _ = replay.reset(seed=3 + i)
        for t in range(len(ep["index"])):
            np.testing.assert_allclose(ep["observation.state"][t], obs["policy"])
            np.testing.assert_allclose(ep["observation.critic"][t], obs["critic"])
            raw = push_policy(obs)
            np.testing.assert_allclose(ep["action.raw"][t], raw)
            # PD target = default + scale * (the action the env acts on, clipped to its bounds)
            np.testing.assert_allclose(
                ep["action"][t], np.linspace(0.1, 0.2, 2) + 0.5 * np.clip(raw, -1, 1), rtol=1e-6
            )
            obs, reward, term, trunc, _ = replay.step(raw)
            assert ep["next.reward"][t, 0] == pytest.approx(reward, rel=1e-6)
            assert ep["next.terminated"][t, 0] == term and ep["next.truncated"][t, 0] == trunc
        assert ep["next.done"][-1, 0] and not ep["next.done"][:-1].any()
        lengths.append(len(ep["index"]))
    assert min(lengths) < 15 == max(lengths), "expected both terminated and truncated episodes"
    again = export_rollouts(TinyTrackEnv(), 4, tmp_path / "again", policy=push_policy, seed=3)
    np.testing.assert_array_equal(load_lerobot(again).column("action"), data.column("action"))


def test_rollouts_fall_back_to_g1_pd_constants(tmp_path):
    env = TinyTrackEnv(dim=29, with_attrs=False, horizon=5)
    data = load_lerobot(
        export_rollouts(env, 1, tmp_path / "ds", policy=lambda obs: np.full(29, 0.5))
    )
    np.testing.assert_allclose(
        data.episode(0)["action"][0], g1.DEFAULT_JOINT_POS + 0.5 * g1.ACTION_SCALE, rtol=1e-6
    )
    assert data.features["action"].names == g1.JOINT_NAMES
    with pytest.raises(InvalidConfig, match="PD targets cannot be formed"):
        export_rollouts(TinyTrackEnv(dim=3, with_attrs=False), 1, tmp_path / "bad", policy="zero")
    # no policy: the reference replay, which needs a reference clip (never zero actions silently)
    with pytest.raises(InvalidConfig, match="no reference clip to replay"):
        export_rollouts(TinyTrackEnv(), 1, tmp_path / "none")
    assert not (tmp_path / "none").exists()


def test_rollouts_with_policy_file(tmp_path):
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    # a linear ONNX policy: action = obs @ W, W maps (x0, x1, phase) -> (x0, -x1)
    weight = np.array([[1.0, 0.0], [0.0, -1.0], [0.0, 0.0]], dtype=np.float32)
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["obs", "W"], ["action"])],
        "linear_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 3])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, [1, 2])],
        initializer=[numpy_helper.from_array(weight, "W")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    path = tmp_path / "policy.onnx"
    onnx.save(model, str(path))
    data = load_lerobot(export_rollouts(TinyTrackEnv(horizon=4), 1, tmp_path / "ds", policy=path))
    ep = data.episode(0)
    x = ep["observation.state"][:, :2]
    np.testing.assert_allclose(ep["action.raw"], np.stack([x[:, 0], -x[:, 1]], 1), atol=1e-6)
    with pytest.raises(InvalidConfig, match="valid choices: .onnx, .zip"):
        export_rollouts(TinyTrackEnv(), 1, tmp_path / "x", policy=obj_file(tmp_path))


def obj_file(tmp_path: Path) -> Path:
    p = tmp_path / "policy.pkl"
    p.write_bytes(b"not a policy")
    return p


@pytest.fixture(scope="module")
def flat_scene(clip, tmp_path_factory) -> Path:
    """A real scene folder (flat ground, the walking clip) saved with the scenes package."""
    from meshmimic_envs.scenes.scene import Scene, save_scene
    from meshmimic_envs.terrain import Terrain

    scene = Scene(
        name="ExportFlat",
        terrain=Terrain(name="flat"),
        clip=clip,
        card={
            "description": "flat ground",
            "source": "synthetic walking clip",
            "licence": "CC0 test data",
        },
    )
    return save_scene(scene, tmp_path_factory.mktemp("scenes") / "ExportFlat")


def test_reference_replay_on_a_meshmimic_env(flat_scene, tmp_path):
    from meshmimic_envs.envs.registration import register_scene

    env_id, other = register_scene(scene_dir=flat_scene, name="ExportFlat")
    try:
        data = load_lerobot(export_rollouts(env_id, 2, tmp_path / "ds", max_steps=8, seed=1))
        env = gym.make(env_id, play=True)
        ref = env.unwrapped.ref
        q0, scale = env.unwrapped.default_joint_pos, env.unwrapped.action_scale
        structure = env.unwrapped.observation_structure["policy"]
        env.close()
    finally:
        gym.registry.pop(env_id, None)
        gym.registry.pop(other, None)
    # 2 disjoint windows of 8 steps (frames 0-7 and 8-15) of the 30-frame clip
    assert data.num_episodes == 2 and data.fps == 50 and data.num_frames == 16
    assert [data.episode_info(i)["meshmimic/start_frame"] for i in (0, 1)] == [0, 8]
    assert data.episode_info(0)["meshmimic/kind"] == "reference_replay"
    assert data.features["action"].names == g1.JOINT_NAMES
    for i, start in ((0, 0), (1, 8)):
        ep = data.episode(i)
        frames = np.arange(start, start + 8)
        # the action is the next reference pose, the observed joints the current one
        np.testing.assert_allclose(ep["action"], ref.joint_pos[frames + 1], atol=1e-5)
        np.testing.assert_allclose(
            ep["action.raw"], (ref.joint_pos[frames + 1] - q0) / scale, atol=1e-5
        )
        rel = ep["observation.state"][:, structure["joint_pos_rel"]]
        np.testing.assert_allclose(rel, ref.joint_pos[frames] - q0, atol=1e-5)
        assert not ep["next.terminated"].any()
    # not zeros, not frozen: the knees swing
    knee = g1.joint_index("left_knee_joint")
    assert np.ptp(data.episode(0)["action"][:, knee]) > 0.05


def test_observation_names_come_from_joints_and_bodies(flat_scene):
    from meshmimic_envs.envs.registration import register_scene
    from meshmimic_envs.export.rollouts import rollout_features

    env_id, other = register_scene(scene_dir=flat_scene, name="ExportFlat")
    try:
        env = gym.make(env_id)
        features = rollout_features(env)
        structure = env.unwrapped.observation_structure
        env.close()
    finally:
        gym.registry.pop(env_id, None)
        gym.registry.pop(other, None)
    state, critic = features["observation.state"].names, features["observation.critic"].names
    assert len(set(state)) == len(state) and len(set(critic)) == len(critic)
    ref = structure["policy"]["ref_joint_pos"]
    # 5 past frames, the current one, 5 future ones: the current knee is 5 * 29 + 3 in
    assert state[ref.start] == "ref_joint_pos.t-5.left_hip_pitch_joint"
    assert state[ref.start + 5 * 29 + 3] == "ref_joint_pos.t.left_knee_joint"
    assert state[ref.stop - 1] == "ref_joint_pos.t+5.right_wrist_yaw_joint"
    assert state[structure["policy"]["joint_vel"]][3] == "joint_vel.left_knee_joint"
    assert state[structure["policy"]["ref_anchor_ori_b"]][:2] == (
        "ref_anchor_ori_b.r00",
        "ref_anchor_ori_b.r01",
    )
    assert state[structure["policy"]["base_ang_vel_b"]] == tuple(
        f"base_ang_vel_b.{a}" for a in "xyz"
    )
    body_pos = critic[structure["critic"]["body_pos_b"]]
    assert body_pos[:3] == tuple(f"body_pos_b.{g1.TRACKED_BODIES[0]}.{a}" for a in "xyz")
    scan = critic[structure["critic"]["height_scan"]]
    assert len(scan) == 121 and scan[0] == "height_scan.x-0.50.y-0.50"
    assert scan[1] == "height_scan.x-0.40.y-0.50" and scan[60] == "height_scan.x+0.00.y+0.00"
    assert not [n for n in state + critic if re.fullmatch(r"[a-z_]+\.\d+", n)]  # no <term>.<i>


def test_cli_default_rolls_out_the_scenes_trained_policy(tmp_path, capsys):
    """Walk1 has a committed policy bundle: ``export`` without ``--policy`` rolls it out (in the
    -NoStateEst env it was trained for) from start frames spread over the clip."""
    pytest.importorskip("onnxruntime")
    from meshmimic_envs.cli import main
    from meshmimic_envs.export.rollouts import bundle_policy, scene_policy

    found = scene_policy("Walk1")
    assert found is not None and found.env_id == "MeshMimic-Walk1-NoStateEst-v0"
    out = tmp_path / "walk1"
    args = ["export", "--scene", "Walk1", "--episodes", "2", "--max-steps", "50", "--out", str(out)]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "walk1-nostateest" in err and "MeshMimic-Walk1-NoStateEst-v0" in err
    data = load_lerobot(out)
    # Walk1 has 601 frames at 50 Hz; 2 s kept after the last start: middles of 2 bins of [0, 500]
    assert [data.episode_info(i)["meshmimic/start_frame"] for i in (0, 1)] == [125, 375]
    policy = bundle_policy(found.bundle)
    for i in (0, 1):
        ep = data.episode(i)
        assert len(ep["action"]) == 50 and not ep["next.terminated"].any()  # it walks the 1 s
        for k in (0, 17, 49):  # the recorded action is the bundle's output on the recorded obs
            np.testing.assert_allclose(
                ep["action.raw"][k], policy(ep["observation.state"][k]), atol=1e-5
            )
        assert np.ptp(ep["action"], axis=0).max() > 0.1
    assert "the trained policy bundle walk1-nostateest" in (out / "README.md").read_text()


def test_installed_copy_wins_over_hugging_faces_datasets_package(tmp_path, monkeypatch):
    """Beside LeRobot, site-packages/datasets is Hugging Face's `datasets`: a wheel install must
    read its own scenes (meshmimic_envs/_datasets) and policy bundles (_policies)."""
    import meshmimic_envs
    from meshmimic_envs.export.rollouts import policies_root
    from meshmimic_envs.scenes.scene import datasets_root

    site = tmp_path / "site-packages"
    for folder in ("datasets", "assets/policies", "meshmimic_envs/_datasets"):
        (site / folder).mkdir(parents=True)
    (site / "meshmimic_envs/_policies").mkdir()
    monkeypatch.setattr(meshmimic_envs, "__file__", str(site / "meshmimic_envs/__init__.py"))
    monkeypatch.delenv("MESHMIMIC_DATASETS", raising=False)
    monkeypatch.delenv("MESHMIMIC_POLICIES", raising=False)
    assert datasets_root() == site / "meshmimic_envs/_datasets"
    assert policies_root() == site / "meshmimic_envs/_policies"
    (site / "pyproject.toml").write_text("")  # a source checkout: its top-level folders win
    assert datasets_root() == site / "datasets"
    assert policies_root() == site / "assets/policies"


def test_start_frames_and_replay_windows_known_answers():
    from meshmimic_envs.export.rollouts import replay_windows, spread_start_frames

    # 601 frames, 100 steps kept: starts are the middles of 10 bins of [0, 500]
    assert spread_start_frames(601, 10, 100) == [25, 75, 125, 175, 225, 275, 325, 375, 425, 475]
    assert spread_start_frames(601, 1, 100) == [250]
    # 30 frames = 29 steps: 2 windows of 14, or 3 of 9 (disjoint); at least 20: they overlap
    assert replay_windows(30, 2) == [(0, 14), (14, 14)]
    assert replay_windows(30, 3, max_steps=5) == [(0, 5), (5, 5), (10, 5)]
    assert replay_windows(30, 3, min_steps=20) == [(0, 20), (4, 20), (9, 20)]
    with pytest.raises(InvalidConfig, match="at most 10 distinct windows"):
        replay_windows(30, 11, min_steps=20)


def test_cli_exports_every_built_scene_clip(flat_scene, tmp_path, monkeypatch):
    from meshmimic_envs.cli import main

    monkeypatch.setenv("MESHMIMIC_DATASETS", str(flat_scene.parent))
    assert main(["export", "clip", "--all-scenes", "--out", str(tmp_path / "all")]) == 0
    data = load_lerobot(tmp_path / "all" / "ExportFlat")
    assert data.num_frames == 30 and data.episode_info(0)["meshmimic/scene"] == "ExportFlat"
    monkeypatch.setenv("MESHMIMIC_DATASETS", str(tmp_path / "empty"))
    assert main(["export", "clip", "--all-scenes", "--out", str(tmp_path / "none")]) == 2


def test_scene_clip_export_ships_terrain_and_card(flat_scene, tmp_path):
    from meshmimic_envs.export import export_scene_clip

    root = export_scene_clip(flat_scene, tmp_path / "ds")
    readme = (root / "README.md").read_text()
    assert (
        "ExportFlat" in readme and "synthetic walking clip" in readme and "CC0 test data" in readme
    )
    assert (root / "meta/terrain/terrain.obj").read_bytes() == (
        flat_scene / "terrain.obj"
    ).read_bytes()
    assert "meta/terrain/terrain.obj" in readme


def test_cli_rollouts_of_a_scene_by_name(flat_scene, tmp_path, monkeypatch, capsys):
    from meshmimic_envs.cli import main
    from meshmimic_envs.envs.registration import register_scene

    monkeypatch.setenv("MESHMIMIC_DATASETS", str(flat_scene.parent))
    ids = register_scene("ExportFlat")
    out = tmp_path / "ds"
    args = ["--scene", "ExportFlat", "--episodes", "2", "--max-steps", "4"]
    try:
        assert main(["export", "rollouts", *args, "--out", str(out)]) == 0
        # the short form, without the action word
        assert main(["export", *args, "--out", str(out), "--append", "--seed", "7"]) == 0
        assert main(["export", "--scene", "ExportFlat", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "missing --episodes" in err and "recording the reference replay" in err
    finally:
        for env_id in ids:
            gym.registry.pop(env_id, None)
    data = load_lerobot(out)
    assert data.num_episodes == 4 and data.episode_info(2)["meshmimic/seed"] == 7
    readme = (out / "README.md").read_text()
    assert "MeshMimic ExportFlat: reference replay" in readme and "CC0 test data" in readme
    assert "the reference replay" in readme
    terrain = (flat_scene / "terrain.obj").read_bytes()
    assert (out / "meta/terrain/terrain.obj").read_bytes() == terrain
    assert "`meshmimic export rollouts --scene ExportFlat --episodes 2 --seed 7" in readme


# --- safety: no overwrite, append, interrupted exports -------------------------------------------


def test_no_overwrite_without_flag_and_overwrite_replaces(clip, clip2, tmp_path):
    root = export_clip(clip, tmp_path / "ds")
    before = tree_digest(root)
    with pytest.raises(DatasetExists, match="already exists; pass overwrite"):
        export_clip(clip2, root)
    assert tree_digest(root) == before
    export_clip(clip2, root, mode="overwrite")
    assert load_lerobot(root).num_frames == clip2.num_frames
    precious = tmp_path / "home"
    precious.mkdir()
    (precious / "thesis.tex").write_text("do not delete")
    with pytest.raises(DatasetExists, match="refusing to overwrite .* not a LeRobot dataset"):
        export_clip(clip, precious, mode="overwrite")
    assert (precious / "thesis.tex").read_text() == "do not delete"


def test_append_adds_episodes_and_keeps_existing_files(clip, clip2, tmp_path):
    root = export_clip(clip, tmp_path / "ds")
    first = (root / "data/chunk-000/file-000.parquet").read_bytes()
    export_clip(clip2, root, mode="append")
    data = load_lerobot(root)
    assert data.num_episodes == 2 and data.num_frames == 50 and len(data.tasks) == 2
    assert (root / "data/chunk-000/file-000.parquet").read_bytes() == first
    assert (root / "data/chunk-000/file-001.parquet").is_file()
    assert (
        data.episode_info(1)["data/file_index"] == 1
        and data.episode_info(1)["dataset_from_index"] == 30
    )
    np.testing.assert_allclose(data.episode(1)["action"], clip2.joint_pos.astype(np.float32))
    assert data.episode(1)["task_index"][0, 0] == 1
    with pytest.raises(InvalidDataset, match="feature 'action.raw' differs"):
        export_rollouts(
            TinyTrackEnv(dim=29, with_attrs=False, horizon=3), 1, root, mode="append", policy="zero"
        )
    assert load_lerobot(root).num_episodes == 2


def bad_midway(clip: Clip, clip2: Clip):
    """Two good episodes, then one whose state has a wrong shape (a real validation failure in the
    writer)."""
    from meshmimic_envs.export.clip_dataset import clip_episode

    yield clip_episode(clip)
    yield clip_episode(clip2)
    broken = clip_episode(clip)
    broken.frames["observation.state"] = broken.frames["observation.state"][:, :60]
    yield broken


@pytest.mark.parametrize("mode", ["overwrite", "append"])
def test_interrupted_export_leaves_existing_dataset_intact(clip, clip2, tmp_path, mode):
    from meshmimic_envs.export.clip_dataset import clip_features

    root = export_clip(clip, tmp_path / "ds")
    before = tree_digest(root)
    with pytest.raises(InvalidDataset, match=r"episode \d: observation.state has shape \(30, 60\)"):
        export_lerobot(
            root, bad_midway(clip, clip2), features=clip_features(clip), fps=50, mode=mode
        )
    assert tree_digest(root) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"], "temp folder left behind"
    assert load_lerobot(root).num_episodes == 1


class DivergingEnv(TinyTrackEnv):
    """Fails inside ``step`` in its third episode, as a diverging simulation does."""

    resets = 0

    def reset(self, *, seed=None, options=None):
        self.resets += 1
        return super().reset(seed=seed, options=options)

    def step(self, action):
        if self.resets == 3 and self.t == 4:
            raise FloatingPointError("simulation diverged")
        return super().step(action)


def test_env_failure_midway_leaves_existing_rollouts_intact(tmp_path):
    root = export_rollouts(TinyTrackEnv(), 2, tmp_path / "ds", policy=push_policy)
    before = tree_digest(root)
    for mode in ("append", "overwrite"):
        with pytest.raises(FloatingPointError, match="diverged"):
            export_rollouts(DivergingEnv(), 5, root, policy=push_policy, mode=mode)
        assert tree_digest(root) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
    export_rollouts(TinyTrackEnv(), 1, root, policy=push_policy, mode="append")
    assert load_lerobot(root).num_episodes == 3


@pytest.mark.parametrize("atomic", [True, False])
def test_replace_dir_swaps_folders(tmp_path, monkeypatch, atomic):
    from meshmimic_envs import atomic as atomic_module

    if not atomic:
        monkeypatch.setattr(atomic_module, "_exchange", lambda a, b: False)
    new, target = tmp_path / "new", tmp_path / "target"
    new.mkdir()
    target.mkdir()
    (new / "f").write_text("new")
    (target / "f").write_text("old")
    atomic_module.replace_dir(new, target)
    assert (target / "f").read_text() == "new" and (new / "f").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new", "target"]


def test_non_finite_and_undeclared_features_are_refused(clip, tmp_path):
    from meshmimic_envs.export.clip_dataset import clip_episode, clip_features

    ep = clip_episode(clip)
    ep.frames["observation.state"] = ep.frames["observation.state"].copy()
    ep.frames["observation.state"][5, 3] = np.nan
    with pytest.raises(InvalidDataset, match="non-finite values \\(first at frame 5\\)"):
        export_lerobot(tmp_path / "a", [ep], features=clip_features(clip), fps=50)
    ep = clip_episode(clip)
    ep.frames["extra"] = np.zeros(30)
    with pytest.raises(InvalidDataset, match=r"undeclared \['extra'\]"):
        export_lerobot(tmp_path / "b", [ep], features=clip_features(clip), fps=50)
    with pytest.raises(InvalidDataset, match="no episodes to write"):
        export_lerobot(tmp_path / "c", [], features=clip_features(clip), fps=50)
    assert not any(tmp_path.iterdir())


def test_fractional_fps_clip_is_refused(clip, tmp_path):
    from dataclasses import replace

    with pytest.raises(InvalidClip, match="not a whole number.*resample"):
        export_clip(replace(clip, fps=29.97), tmp_path / "ds")


def test_reader_refuses_missing_tasks_or_episodes(clip, tmp_path):
    root = export_clip(clip, tmp_path / "ds")
    (root / "meta/tasks.parquet").unlink()
    with pytest.raises(
        InvalidDataset, match="tasks.parquet: missing; the official loader would fall back"
    ):
        load_lerobot(root)
    root = export_clip(clip, tmp_path / "ds2")
    (root / "meta/episodes/chunk-000/file-000.parquet").unlink()
    with pytest.raises(InvalidDataset, match="no episodes files"):
        load_lerobot(root)
    root = export_clip(clip, tmp_path / "ds3")
    info = json.loads((root / "meta/info.json").read_text())
    info["codebase_version"] = "v2.1"
    (root / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(InvalidDataset, match="codebase_version 'v2.1' is not supported"):
        load_lerobot(root)


def test_small_data_files_split_into_several(tmp_path):
    root = export_rollouts(TinyTrackEnv(), 3, tmp_path / "ds", policy=push_policy)
    split = tmp_path / "split"
    data = load_lerobot(root)
    eps = [
        EpisodeData(
            task=data.task(i),
            frames={
                k: v
                for k, v in data.episode(i).items()
                if k in data.features
                and k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")
            },
        )
        for i in range(3)
    ]
    feats = {
        k: f
        for k, f in data.features.items()
        if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")
    }
    export_lerobot(split, eps, features=feats, fps=50, data_files_size_in_mb=0)
    assert len(list((split / "data/chunk-000").glob("*.parquet"))) == 3
    np.testing.assert_array_equal(load_lerobot(split).column("action"), data.column("action"))


# --- videos --------------------------------------------------------------------------------------


def test_video_feature_round_trip(tmp_path):
    env = TinyTrackEnv(render_mode="rgb_array", horizon=6)
    root = export_rollouts(env, 2, tmp_path / "ds", policy=lambda obs: np.zeros(2), render=True)
    data = load_lerobot(root)
    key = "observation.images.render"
    assert data.video_keys == (key,)
    assert (
        data.info["video_path"]
        == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    vinfo = data.info["features"][key]["info"]
    assert (
        vinfo["video.codec"] == "h264" and vinfo["video.height"] == 16 and vinfo["video.fps"] == 50
    )
    assert (root / "videos" / key / "chunk-000/file-000.mp4").is_file()
    assert data.episode_info(1)[f"videos/{key}/from_timestamp"] == pytest.approx(6 / 50)
    frames = data.video_frames(1, key)
    assert frames.shape == (6, 16, 24, 3)
    # red channel = 40 * t at the frame before step t (h264 is lossy: a few levels of error)
    np.testing.assert_allclose(frames[..., 0].mean(axis=(1, 2)), 40 * np.arange(6), atol=6)
    assert data.stats[key]["mean"].shape == (3, 1, 1)


# --- CLI -----------------------------------------------------------------------------------------


def test_cli_clip_export_refuses_overwrite_and_appends(clip, tmp_path, capsys):
    from meshmimic_envs.cli import main

    path = clip.save(tmp_path / "clip.npz")
    out = tmp_path / "ds"
    assert main(["export", "clip", str(path), "--out", str(out)]) == 0
    assert main(["export", "clip", str(path), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["export", "clip", str(path), "--out", str(out), "--append"]) == 0
    assert main(["export", "info", str(out)]) == 0
    assert json.loads(capsys.readouterr().out.split("\n}\n")[-2] + "\n}")["episodes"] == 2
    assert (
        main(
            [
                "export",
                "rollouts",
                "--scene",
                "NoSuchScene",
                "--episodes",
                "1",
                "--out",
                str(tmp_path / "r"),
            ]
        )
        == 2
    )


# --- lerobot-doctor (PyPI) on our exports --------------------------------------------------------

# every warning lerobot-doctor 0.2.0 gives on our exports, with its reason in docs/lerobot.md
DOCTOR_EXPLAINED = (
    r"(observation\.(state|critic)|action(\.raw)?|next\.\w+)\[\d+\]: zero variance",
    r"next\.(done|terminated|truncated): zero variance",
    r"observation\.(state|critic): \d+ constant dimension\(s\) across ALL episodes",
    r"stats\.json\[action(\.raw)?\]: \d+ dimension\(s\) have zero std",
    r"(observation\.(state|critic)|action(\.raw)?)\[\d+\]: \d+ extreme outlier\(s\)",
    r"action(\.raw)?\[\d+\]: [\d.]+% of values at (maximum|minimum)",
    r"action: 29 dimensions is unusually large",
    r"VLA \(Vision-Language-Action\): no image/video features",
    r"(action(\.raw)?|observation\.(state|critic)): distribution shift detected",
    r"(action|observation\.state)\[\d+\]: stuck/static in",
)


def _lerobot_doctor() -> str | None:
    import shutil

    return os.environ.get("LEROBOT_DOCTOR") or shutil.which("lerobot-doctor")


@pytest.mark.slow
@pytest.mark.skipif(
    _lerobot_doctor() is None,
    reason="lerobot-doctor is not installed (pip install lerobot-doctor, in its own venv; "
    "LEROBOT_DOCTOR=/path/to/lerobot-doctor)",
)
def test_lerobot_doctor_finds_nothing_from_the_writer(tmp_path):
    import json
    import subprocess

    pytest.importorskip("onnxruntime")
    from meshmimic_envs.cli import main

    roots = {
        "walk1": ["export", "--scene", "Walk1", "--episodes", "10"],
        "walk1-replay": ["export", "--scene", "Walk1", "--policy", "reference", "--episodes", "4"],
        "cb2-replay": ["export", "--scene", "CB2", "--episodes", "10"],  # the README's command
    }
    for name, args in roots.items():
        assert main([*args, "--out", str(tmp_path / name)]) == 0
    for name in roots:
        run = subprocess.run(
            [_lerobot_doctor(), "check", str(tmp_path / name), "--json"],
            capture_output=True,
            text=True,
            timeout=600,
        )
        report = json.loads(run.stdout)
        assert report["total_episodes"] == int(roots[name][-1])
        for check in report["checks"]:
            assert check["severity"] != "FAIL", (name, check)
            if check["name"] in ("Episode Health", "Per-Episode Summary"):
                assert check["severity"] == "PASS", (name, check)  # no short or duplicate episodes
            for msg in check["messages"]:
                assert "frozen" not in msg["message"].lower(), (name, msg)
                if msg["severity"] == "WARN":
                    assert any(re.match(p, msg["message"]) for p in DOCTOR_EXPLAINED), (name, msg)
