"""Faults that need real processes: concurrent appends, a SIGKILL mid-write, a SIGINT mid-training,
``--resume``; and the scene and bench guarantees of docs/reliability.md."""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.export.clip_dataset import export_clip
from meshmimic_envs.export.lerobot_reader import load_lerobot

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
CLIP = REPO / "datasets" / "CB2" / "clip.npz"


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(TESTS), env.get("PYTHONPATH", "")])
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "meshmimic_envs.cli", *args],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _partials(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if ".partial-" in p.name)


@pytest.fixture(scope="module")
def small_clip(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("clip") / "clip.npz"
    Clip.load(CLIP).slice(0, 40).save(path)
    return path


def test_concurrent_appends_lose_no_episode(small_clip, tmp_path):
    """N writers append to one dataset at once (separate processes): every episode is there, with
    contiguous episode and frame indices."""
    root = tmp_path / "ds"
    export_clip(Clip.load(small_clip), root)
    n = 3
    procs = [
        _cli("export", "clip", str(small_clip), "--append", "--out", str(root)) for _ in range(n)
    ]
    results = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, results, strict=True):
        assert p.returncode == 0, err
    data = load_lerobot(root)  # checks contiguous indices and totals
    assert data.num_episodes == 1 + n
    assert data.num_frames == (1 + n) * 40
    ep = data.episodes.column("episode_index").to_pylist()
    assert sorted(ep) == list(range(1 + n))
    assert not _partials(root)


@pytest.mark.slow
def test_concurrent_rollout_appends_lose_no_episode(tmp_path):
    """The same with ``meshmimic export --append`` rollouts of a real scene env."""
    root = tmp_path / "ds"
    args = ["export", "--scene", "CB2", "--episodes", "1", "--max-steps", "5", "--out", str(root)]
    first = _cli(*args)
    assert first.wait(timeout=600) == 0, first.stderr.read()
    procs = [_cli(*args, "--append", "--seed", str(i + 1)) for i in range(3)]
    for p in procs:
        _, err = p.communicate(timeout=900)
        assert p.returncode == 0, err
    assert load_lerobot(root).num_episodes == 4


_SLOW_EXPORT = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from meshmimic_envs.clips.clip import Clip
    from meshmimic_envs.export.clip_dataset import clip_episode, clip_features
    from meshmimic_envs.export.lerobot_writer import export_lerobot

    clip = Clip.load(sys.argv[1])
    marker = Path(sys.argv[3])

    def episodes():
        for i in range(1000):
            yield clip_episode(clip)
            marker.write_text(str(i))
            time.sleep(0.05)

    export_lerobot(sys.argv[2], episodes(), features=clip_features(clip), fps=50,
                   mode=sys.argv[4])
    """
)


@pytest.mark.parametrize("mode", ["create", "append"])
def test_sigkill_mid_export_leaves_nothing_and_is_cleaned(small_clip, tmp_path, mode):
    """A writer killed (SIGKILL) mid-export leaves the dataset as it was; its hidden partial folder
    is removed by the next write to the same folder."""
    root = tmp_path / "ds"
    if mode == "append":
        export_clip(Clip.load(small_clip), root)
    before = sorted(str(p.relative_to(root)) for p in root.rglob("*")) if root.exists() else None
    marker = tmp_path / "marker"
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_EXPORT, str(small_clip), str(root), str(marker), mode],
        env=_env(),
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 300
    while not (marker.exists() and marker.read_text() >= "2") and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    assert _partials(root), "the writer should be mid-write in a partial folder"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    after = sorted(str(p.relative_to(root)) for p in root.rglob("*")) if root.exists() else None
    assert after == before  # nothing published, nothing changed
    assert _partials(root)  # what the killed writer left
    export_clip(Clip.load(small_clip), root, mode="append")  # the next write cleans it
    assert not _partials(root)
    assert load_lerobot(root).num_episodes == (2 if mode == "append" else 1)


def test_live_partials_are_not_cleaned(tmp_path):
    """A partial that a live writer holds is left alone by another writer's cleanup."""
    from meshmimic_envs import atomic

    target = tmp_path / "ds"
    with atomic.atomic_dir(target) as tmp:
        (tmp / "x").write_text("being written")
        assert atomic.clean_partials(target) == []
        assert (tmp / "x").is_file()
    assert (target / "x").read_text() == "being written"


def test_scene_is_published_whole_with_collision(tmp_path, monkeypatch):
    """save_scene writes collision/ inside the folder it publishes; a failure leaves nothing."""
    from meshmimic_envs import atomic
    from meshmimic_envs.errors import InvalidConfig
    from meshmimic_envs.scenes.scene import Scene, load_scene, save_scene

    src = load_scene(REPO / "datasets" / "CB2")
    scene = Scene(name="Mine", terrain=src.terrain, clip=src.clip, card={"x": 1})
    seen = {}
    real = atomic.replace_dir

    def spy(new, target):
        seen["collision"] = sorted(p.name for p in (Path(new) / "collision").iterdir())
        seen["files"] = sorted(p.name for p in Path(new).iterdir())
        return real(new, target)

    monkeypatch.setattr(atomic, "replace_dir", spy)
    folder = save_scene(scene, tmp_path / "Mine")
    assert seen["collision"], "collision pieces must exist before the folder is published"
    assert {"clip.npz", "scene.json", "terrain.obj", "collision"} <= set(seen["files"])
    assert sorted(p.name for p in (folder / "collision").iterdir()) == seen["collision"]
    for bad in ("../../evil", "a/b", "..", "x-y", "a b", ""):
        with pytest.raises(InvalidConfig, match="not valid"):
            save_scene(Scene(name=bad, terrain=src.terrain, clip=src.clip), tmp_path / "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Mine"]


def test_build_scene_hostile_name_writes_nothing(tmp_path, capsys):
    from meshmimic_envs.cli import main

    mocap = tmp_path / "m.npy"
    np.save(mocap, np.zeros((24, 53, 3)))
    out = tmp_path / "ds"
    assert (
        main(["build-scene", "--motion", str(mocap), "--name", "../../evil", "--out", str(out)])
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "build-scene --name '../../evil' is not valid" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npy"]


def test_bench_exits_nonzero_naming_failed_trials(monkeypatch, capsys, tmp_path):
    import meshmimic_envs.train.bench as bench_mod
    from meshmimic_envs.cli import main

    rows = [
        {"scene": "CB2", "algo": "ppo", "seed": 0, "error": "RuntimeError: boom"},
        {"scene": "CB2", "algo": "ppo", "seed": 1, "final_return": 1.0},
    ]
    monkeypatch.setattr(bench_mod, "bench", lambda cfg: {"trials": rows, "plots": []})
    monkeypatch.setattr(bench_mod, "results_table", lambda r: "table")
    rc = main(
        [
            "bench",
            "--scenes",
            "CB2",
            "--timesteps",
            "64",
            "--seeds",
            "0,1",
            "--algos",
            "ppo",
            "--out",
            str(tmp_path / "b"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1
    assert "1 of 2 trials failed: CB2/ppo/seed0" in err[0] and "boom" in err[0]


def _train_args(out: Path, timesteps: int) -> list[str]:
    return [
        "train",
        "--env-id",
        "train_toy_env:MeshMimicToy-v0",
        "--import",
        "train_toy_env",
        "--timesteps",
        str(timesteps),
        "--num-envs",
        "2",
        "--out",
        str(out),
        "--net-arch",
        "16,16",
        "--eval-episodes",
        "0",
        "--no-video",
        "--no-tensorboard",
        "--set",
        "ppo.n_steps=64",
        "--set",
        "ppo.batch_size=64",
        "--set",
        "checkpoint_every=128",
        "--set",
        'vec_env="subproc"',
    ]


def _stats_count(path: Path) -> float:
    with open(path, "rb") as f:
        venv = pickle.load(f)
    return float(venv.obs_rms["policy"].count)


@pytest.mark.slow
def test_sigint_records_interrupted_and_resume_continues(tmp_path):
    """SIGINT mid-training (a real process with subprocess workers): exit 130, one line, the run
    records ``interrupted`` with the reason and a checkpoint; ``--resume`` continues the sample
    count from it with its VecNormalize statistics."""
    from meshmimic_envs.cli import main

    run = tmp_path / "run"
    proc = _cli(*_train_args(run, 10_000_000))
    deadline = time.monotonic() + 400
    while time.monotonic() < deadline and not list((run / "checkpoints").glob("model_*.zip")):
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    lines = [x for x in err.splitlines() if x.strip()]
    assert proc.returncode == 130, err
    assert len(lines) == 1 and "interrupted" in lines[0] and "--resume" in lines[0], err
    record = json.loads((run / "config.json").read_text())
    assert record["status"] == "interrupted" and "SIGINT" in record["error"]
    steps = record["num_timesteps"]
    ckpt = Path(record["checkpoint"])
    assert ckpt.is_file() and ckpt.name == f"model_{steps}_steps.zip"
    stats_at_ckpt = _stats_count(run / "checkpoints" / f"model_vecnormalize_{steps}_steps.pkl")

    # resume to a target a little beyond the checkpoint
    record["train"]["timesteps"] = steps + 256
    (run / "config.json").write_text(json.dumps(record))
    assert main(["train", "--resume", str(run)]) == 0
    done = json.loads((run / "config.json").read_text())
    assert done["status"] == "trained" and done["resumed_from"] == str(ckpt)
    assert done["num_timesteps"] >= steps + 256  # the sample count went on, not from 0
    from stable_baselines3 import PPO

    assert PPO.load(run / "model.zip").num_timesteps == done["num_timesteps"]
    # the statistics continued from the checkpoint's (not fresh: fresh would count ~256)
    assert _stats_count(run / "vecnormalize.pkl") >= stats_at_ckpt + 256 - 1
    # a finished run cannot be resumed; the message says why
    assert main(["train", "--resume", str(run)]) == 2


def test_failed_training_records_failed(tmp_path, monkeypatch):
    """An exception inside training leaves ``failed`` with its one-line reason in config.json."""
    import meshmimic_envs.train.train as train_mod
    from meshmimic_envs.cli import main

    def boom(*a, **k):
        raise RuntimeError("worker died: ConnectionResetError")

    monkeypatch.setattr(train_mod, "build_model", boom)
    sys.path.insert(0, str(TESTS))
    run = tmp_path / "run"
    args = _train_args(run, 256)
    args[args.index('vec_env="subproc"')] = 'vec_env="dummy"'
    assert main(args) == 1
    record = json.loads((run / "config.json").read_text())
    assert record["status"] == "failed"
    assert record["error"] == "RuntimeError: worker died: ConnectionResetError"
