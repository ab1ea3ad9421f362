"""The official LeRobot loader opens our datasets offline: ``LeRobotDataset(repo_id, root=path)``.

Runs where ``lerobot`` (0.4.x, ``lerobot.datasets``) or ``lerobot-dataset`` (import ``ledataset``)
is installed; ``bash scripts/check_lerobot_official.sh`` makes such a venv and runs this file in it.
``HF_HUB_OFFLINE=1`` is set before the loader is imported, so any attempt to reach the hub (which
the loader makes silently when a tasks or episodes file is missing) fails instead of downloading.
"""

from __future__ import annotations

import importlib
import importlib.util
import os

import gymnasium as gym
import numpy as np
import pytest

from meshmimic_envs.clips.kinematics import clip_from_qpos
from meshmimic_envs.export import export_clip, export_rollouts, load_lerobot
from meshmimic_envs.robots import g1

LOADERS = ("lerobot.datasets.lerobot_dataset", "ledataset.datasets.lerobot_dataset")


def _official_loader():
    """``(LeRobotDataset, "")`` or ``(None, why)``; sets the offline flags before any hub import."""
    errors = []
    for name in LOADERS:
        if importlib.util.find_spec(name.split(".")[0]) is None:
            continue
        os.environ["HF_HUB_OFFLINE"] = "1"
        os.environ["HF_DATASETS_OFFLINE"] = "1"
        try:
            return importlib.import_module(name).LeRobotDataset, ""
        except Exception as exc:  # e.g. a torchvision built for another torch
            errors.append(f"{name} is installed but fails to import: {type(exc).__name__}: {exc}")
    return None, "; ".join(errors) or (
        "the official LeRobot loader is not installed (neither lerobot 0.4 nor lerobot-dataset 0.4)"
    )


LeRobotDataset, WHY_NOT = _official_loader()
pytestmark = pytest.mark.skipif(
    LeRobotDataset is None,
    reason=f"{WHY_NOT}; run `bash scripts/check_lerobot_official.sh` to install it in its own venv "
    "and run this test",
)


@pytest.fixture(autouse=True)
def _hub_is_offline():
    from huggingface_hub import constants

    assert constants.HF_HUB_OFFLINE, "HF_HUB_OFFLINE must be on before the loader is imported"


class TinyTrackEnv(gym.Env):
    """x' = x + 0.1 a, reward -|x|^2, Dict(policy, critic) observations (see
    test_export_lerobot.py)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, horizon: int = 12):
        self.horizon, self.dt = horizon, 0.02
        self.observation_space = gym.spaces.Dict(
            {
                "policy": gym.spaces.Box(-np.inf, np.inf, (3,), np.float32),
                "critic": gym.spaces.Box(-np.inf, np.inf, (4,), np.float32),
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.default_joint_pos, self.action_scale = np.array([0.1, 0.2]), np.array([0.5, 0.5])

    def _obs(self):
        return {
            "policy": np.r_[self.x, self.t].astype(np.float32),
            "critic": np.r_[self.x, self.t, np.sum(self.x**2)].astype(np.float32),
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = self.np_random.uniform(-0.5, 0.5, 2), 0
        return self._obs(), {}

    def step(self, action):
        self.x, self.t = self.x + 0.1 * np.clip(action, -1, 1), self.t + 1
        return (
            self._obs(),
            -float(np.sum(self.x**2)),
            bool(np.any(np.abs(self.x) > 1)),
            self.t >= self.horizon,
            {},
        )


def _clip(t_len: int, terrain: str, phase: float):
    qpos = np.tile(g1.default_qpos(), (t_len, 1))
    qpos[:, 0] = np.arange(t_len) / 100.0
    qpos[:, 7 + g1.joint_index("left_knee_joint")] += 0.3 * np.sin(np.arange(t_len) / 5 + phase)
    contacts = np.zeros((t_len, len(g1.CONTACT_NAMES)), dtype=bool)
    contacts[::2, 0] = True
    return clip_from_qpos(qpos, 50, contacts=contacts, terrain_id=terrain, source="test")


def test_official_loader_opens_clip_dataset_offline(tmp_path):
    root = export_clip(_clip(25, "terrain-A", 0.0), tmp_path / "clips", scene="CB2")
    export_clip(_clip(15, "terrain-B", 1.0), root, scene="JB1", mode="append")
    ours = load_lerobot(root)
    ds = LeRobotDataset("meshmimic/clips-test", root=root)
    assert len(ds) == 40 and ds.num_episodes == 2 and ds.fps == 50
    assert ds.meta.total_tasks == 2 and ds.meta.robot_type == "unitree_g1_29dof"
    for i in (0, 24, 25, 39):
        item = ds[i]
        ep = 0 if i < 25 else 1
        assert item["episode_index"].item() == ep and item["index"].item() == i
        assert item["task"] == ours.task(ep), (
            "task strings must survive loading (pandas index metadata)"
        )
        assert isinstance(item["task"], str) and "terrain-" in item["task"]
        np.testing.assert_allclose(
            item["observation.state"].numpy(), ours.column("observation.state")[i]
        )
        np.testing.assert_array_equal(
            item["observation.contacts"].numpy(), ours.column("observation.contacts")[i]
        )
        np.testing.assert_allclose(item["action"].numpy(), ours.column("action")[i])
    np.testing.assert_allclose(
        np.asarray(ds.meta.stats["action"]["mean"]), ours.stats["action"]["mean"]
    )
    assert ds.meta.episodes[1]["dataset_from_index"] == 25
    # timestamps agree with fps to within the loader's tolerance: delta_timestamps queries work
    ds = LeRobotDataset(
        "meshmimic/clips-test", root=root, delta_timestamps={"action": [-0.02, 0.0, 0.02]}
    )
    window = ds[24]["action"].numpy()
    np.testing.assert_allclose(
        window, ours.column("action")[[23, 24, 24]]
    )  # padded at the episode's end
    assert ds[24]["action_is_pad"].tolist() == [False, False, True]


def test_official_loader_opens_rollout_dataset_offline(tmp_path):
    policy = lambda obs: np.sign(obs["policy"][:2]) * (obs["policy"][0] > 0)  # noqa: E731
    root = export_rollouts(TinyTrackEnv(), 3, tmp_path / "rollouts", policy=policy, seed=4)
    ours = load_lerobot(root)
    ds = LeRobotDataset("meshmimic/rollouts-test", root=root)
    assert len(ds) == ours.num_frames and ds.num_episodes == 3
    last = ours.episode_info(2)["dataset_to_index"] - 1
    item = ds[last]
    assert item["next.done"].item() is True
    assert item["next.reward"].item() == pytest.approx(float(ours.column("next.reward")[last, 0]))
    np.testing.assert_allclose(
        item["observation.critic"].numpy(), ours.column("observation.critic")[last]
    )
    np.testing.assert_allclose(item["action"].numpy(), ours.column("action")[last])


def test_official_loader_opens_a_scene_export_with_named_features(tmp_path):
    """A real scene's export (the reference replay of Walk1, from the MeshMimic env): the official
    loader reads its frames and the joint and body names of its features."""
    import meshmimic_envs  # noqa: F401
    from meshmimic_envs.scenes.scene import list_scenes

    if "Walk1" not in list_scenes():
        pytest.skip("the Walk1 scene is not built here (meshmimic build-scene Walk1)")
    root = export_rollouts(
        "MeshMimic-Walk1-NoStateEst-v0", 2, tmp_path / "walk1", policy="reference", max_steps=60
    )
    ours = load_lerobot(root)
    ds = LeRobotDataset("meshmimic/walk1-replay", root=root)
    assert len(ds) == ours.num_frames == 120 and ds.num_episodes == 2
    names = ds.meta.features["observation.state"]["names"]
    assert names == list(ours.features["observation.state"].names)
    assert "joint_pos_rel.left_knee_joint" in names and "ref_joint_pos.t.left_knee_joint" in names
    assert ds.meta.features["action"]["names"] == list(g1.JOINT_NAMES)
    for i in (0, 59, 60, 119):
        np.testing.assert_allclose(ds[i]["action"].numpy(), ours.column("action")[i])
        np.testing.assert_allclose(
            ds[i]["observation.state"].numpy(), ours.column("observation.state")[i]
        )


def test_hand_built_tasks_file_loads_like_the_pandas_one(tmp_path):
    """The pyarrow-only tasks file (written where pandas is missing) reads as the pandas one."""
    import pandas as pd
    import pyarrow.parquet as pq

    from meshmimic_envs.export.lerobot_writer import tasks_table, write_tasks

    tasks = ["Track the CB2 reference motion", "Walk over the boxes", "ünïcode task"]
    write_tasks(tasks, tmp_path / "pandas.parquet", use_pandas=True)
    pq.write_table(tasks_table(tasks), tmp_path / "arrow.parquet")
    a, b = pd.read_parquet(tmp_path / "pandas.parquet"), pd.read_parquet(tmp_path / "arrow.parquet")
    assert list(b.index) == tasks and b.loc[tasks[1], "task_index"] == 1
    pd.testing.assert_frame_equal(a, b, check_index_type=False)
    # and the official loader reads task strings from it
    root = export_clip(_clip(10, "terrain-A", 0.0), tmp_path / "ds")
    export_clip(_clip(10, "terrain-B", 0.5), root, mode="append")
    ours = load_lerobot(root)
    pq.write_table(tasks_table(list(ours.tasks)), root / "meta/tasks.parquet")
    ds = LeRobotDataset("meshmimic/arrow-tasks", root=root)
    assert ds[0]["task"] == ours.tasks[0] and ds[15]["task"] == ours.tasks[1]


def test_datasets_written_by_the_official_writer_read_and_append(tmp_path):
    """Interop the other way: our reader opens an official dataset and our writer appends to it."""
    from meshmimic_envs.export import EpisodeData, Feature, export_lerobot

    features = {
        "observation.state": {"dtype": "float32", "shape": (3,), "names": ["a", "b", "c"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["u", "v"]},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    }
    root = tmp_path / "official"
    ds = LeRobotDataset.create(
        "meshmimic/official",
        fps=50,
        features=features,
        root=root,
        robot_type="unitree_g1_29dof",
        use_videos=False,
    )
    rng = np.random.default_rng(0)
    for ep, length in enumerate((7, 5)):
        for _ in range(length):
            ds.add_frame(
                {
                    "observation.state": rng.normal(size=3).astype(np.float32),
                    "action": rng.normal(size=2).astype(np.float32),
                    "next.reward": np.array([ep], dtype=np.float32),
                    "task": f"task {ep}",
                }
            )
        ds.save_episode()
    ds.finalize()

    ours = load_lerobot(root)
    assert ours.num_episodes == 2 and ours.num_frames == 12 and ours.tasks == ("task 0", "task 1")
    np.testing.assert_array_equal(ours.episode(1)["next.reward"][:, 0], np.ones(5))

    ours_features = {
        k: Feature(dtype=v["dtype"], shape=v["shape"], names=v["names"])
        for k, v in features.items()
    }
    new = EpisodeData(
        task="task 1",
        frames={
            "observation.state": np.zeros((4, 3)),
            "action": np.ones((4, 2)),
            "next.reward": np.full(4, 2.0),
        },
    )
    export_lerobot(root, [new], features=ours_features, fps=50, mode="append")
    ds = LeRobotDataset("meshmimic/official", root=root)
    assert len(ds) == 16 and ds.num_episodes == 3 and ds.meta.total_tasks == 2
    assert ds[12]["task"] == "task 1" and ds[15]["action"].tolist() == [1.0, 1.0]
    assert ds[12]["episode_index"].item() == 2 and ds[12]["task_index"].item() == 1


def _has_torchcodec() -> bool:
    try:
        import torchcodec.decoders  # noqa: F401
    except Exception:  # missing, or its FFmpeg libraries are missing (OSError/RuntimeError)
        return False
    return True


@pytest.mark.skipif(
    not _has_torchcodec(),
    reason="video decoding in the official loader needs "
    "torchcodec and FFmpeg's shared libraries (LEROBOT_VIDEO=1 bash "
    "scripts/check_lerobot_official.sh installs them)",
)
def test_official_loader_decodes_our_videos(tmp_path):
    class Rendering(TinyTrackEnv):
        def render(self):
            img = np.zeros((16, 24, 3), dtype=np.uint8)
            img[..., 0], img[..., 1] = np.uint8(min(255, 40 * self.t)), 128
            return img

    root = export_rollouts(
        Rendering(horizon=6), 2, tmp_path / "video", render=True, policy=lambda obs: np.zeros(2)
    )
    ours = load_lerobot(root)
    ds = LeRobotDataset("meshmimic/video-test", root=root, video_backend="torchcodec")
    key = "observation.images.render"
    for i in (0, 5, 6, 8, 11):  # episode 1 starts at frame 6 of the same mp4
        img = ds[i][key].numpy()  # (3, H, W) float in [0, 1]
        t = i % 6
        assert img.shape == (3, 16, 24)
        assert (
            abs(img[0].mean() - 40 * t / 255) < 6 / 255 and abs(img[1].mean() - 128 / 255) < 6 / 255
        )
        ep = 0 if i < 6 else 1
        np.testing.assert_allclose(
            img.transpose(1, 2, 0) * 255, ours.video_frames(ep, key)[t], atol=3
        )
