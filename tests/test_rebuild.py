"""Byte-identical rebuilds: ``meshmimic build-scene <Scene>`` writes the committed files again, byte
for byte (fixed zip dates in ``clip.npz``, no timings and no machine paths in the JSON files)."""

from __future__ import annotations

import json
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from meshmimic_envs.npz import savez_deterministic
from meshmimic_envs.scenes.scene import CANONICAL_SCENES

REPO = Path(__file__).resolve().parents[1]
DATASETS = REPO / "datasets"


def _tracked(scene: str) -> list[str]:
    out = subprocess.run(
        ["git", "ls-files", f"datasets/{scene}"], cwd=REPO, capture_output=True, text=True
    )
    files = [Path(p).relative_to(f"datasets/{scene}").as_posix() for p in out.stdout.split()]
    if out.returncode != 0 or not files:  # not a git checkout: the folder as it is
        files = [
            p.relative_to(DATASETS / scene).as_posix()
            for p in (DATASETS / scene).rglob("*")
            if p.is_file()
        ]
    return sorted(files)


def _why_npz_differs(a: Path, b: Path) -> str:
    x, y = np.load(a), np.load(b)
    if x.files != y.files:
        return f"members {x.files} != {y.files}"
    diffs = {}
    for k in x.files:
        if x[k].dtype != y[k].dtype or x[k].shape != y[k].shape:
            diffs[k] = "dtype/shape"
        elif x[k].dtype.kind == "f" and not np.array_equal(x[k], y[k]):
            diffs[k] = float(np.abs(x[k] - y[k]).max())
        elif x[k].dtype.kind != "f" and not np.array_equal(x[k], y[k]):
            diffs[k] = "values"
    return f"array differences {diffs}" if diffs else "same arrays, different zip bytes"


def _rebuild_and_compare(scene: str, tmp_path: Path) -> None:
    from meshmimic_envs.envs.registration import register_scene
    from meshmimic_envs.scenes.build import build_scene

    try:
        folder = build_scene(scene, out_root=tmp_path)
    finally:  # build_scene registers the env id on the new folder: point it back
        register_scene(scene_dir=DATASETS / scene, name=scene)
    differ = []
    for rel in _tracked(scene):
        a, b = DATASETS / scene / rel, folder / rel
        if not b.is_file():
            differ.append(f"{rel}: not rebuilt")
        elif a.read_bytes() != b.read_bytes():
            why = _why_npz_differs(a, b) if rel.endswith(".npz") else "bytes differ"
            differ.append(f"{rel}: {why}")
    extra = sorted(
        p.relative_to(folder).as_posix()
        for p in folder.rglob("*")
        if p.is_file() and p.relative_to(folder).as_posix() not in _tracked(scene)
    )
    assert not differ, f"rebuilt {scene} differs from the committed files: {differ}"
    assert not extra, f"rebuild writes untracked files: {extra}"


def test_savez_deterministic_same_bytes_and_readable(tmp_path):
    arrays = {"a": np.arange(6.0).reshape(2, 3), "names": np.array(["x", "yz"]), "n": np.int64(3)}
    savez_deterministic(tmp_path / "1.npz", arrays)
    savez_deterministic(tmp_path / "2.npz", arrays)
    assert (tmp_path / "1.npz").read_bytes() == (tmp_path / "2.npz").read_bytes()
    with np.load(tmp_path / "1.npz") as z:
        assert z.files == ["a", "names", "n"]
        assert np.array_equal(z["a"], arrays["a"]) and list(z["names"]) == ["x", "yz"]
    with zipfile.ZipFile(tmp_path / "1.npz") as zf:
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}


def test_clip_save_is_byte_stable(tmp_path):
    from meshmimic_envs.clips.clip import Clip

    clip = Clip.load(DATASETS / "JB2" / "clip.npz")
    clip.save(tmp_path / "a.npz")
    clip.save(tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert (tmp_path / "a.npz").read_bytes() == (DATASETS / "JB2" / "clip.npz").read_bytes()


def test_portable_paths_name_no_machine_folder():
    from meshmimic_envs.assets import cache_dir
    from meshmimic_envs.scenes.build import portable_paths

    inside = str(cache_dir() / "holosoma" / "box1.obj")
    out = portable_paths(
        {"files": [{"file": inside, "sha256": "x"}], "n": 1, "other": "/elsewhere"}
    )
    assert out == {
        "files": [{"file": "$MESHMIMIC_CACHE/holosoma/box1.obj", "sha256": "x"}],
        "n": 1,
        "other": "/elsewhere",
    }


@pytest.mark.parametrize("scene", CANONICAL_SCENES)
def test_committed_scene_files_hold_no_machine_paths_or_timings(scene):
    from meshmimic_envs.assets import cache_dir

    home, cache = str(Path.home()), str(cache_dir())
    for name in ("scene.json", "primitives.json"):
        text = (DATASETS / scene / name).read_text()
        assert cache not in text and f'"{home}/' not in text, f"{scene}/{name} names a local path"
    card = json.loads((DATASETS / scene / "scene.json").read_text())
    assert "seconds" not in card["build"] and "progress" not in card["build"]["retarget_cfg"]
    assert "seconds_per_frame" not in card["metrics"] and "timings" not in json.dumps(card)


def test_jb2_rebuild_is_byte_identical(tmp_path):
    """JB2 (a CMU BVH jump, 83 frames) builds in seconds: the default suite's rebuild check."""
    from meshmimic_envs.assets import cmu_dir
    from meshmimic_envs.errors import AssetUnavailable

    try:
        cmu_dir()
    except AssetUnavailable as exc:
        pytest.skip(str(exc))
    _rebuild_and_compare("JB2", tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("scene", [s for s in CANONICAL_SCENES if s != "JB2"])
def test_rebuild_is_byte_identical(scene, tmp_path):
    _rebuild_and_compare(scene, tmp_path)
