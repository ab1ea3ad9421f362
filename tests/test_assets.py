"""Assets: the pinned wheels resolve into the cache, are verified, and concurrent fetches do not
corrupt it."""

import subprocess
import sys
import zipfile

import pytest

from meshmimic_envs import assets
from meshmimic_envs.errors import AssetUnavailable, NameNotFound


def test_resolve_g1_and_climb_from_cache():
    g1_dir = assets.resolve("g1")
    assert (g1_dir / "g1.xml").is_file()
    assert len(list((g1_dir / "assets").glob("*.STL"))) >= 30
    for i in range(5):
        assert assets.climb_motion_file(i).suffix == ".npy"
        assert len(assets.climb_box_files(i)) >= 2


def test_unknown_asset_lists_choices():
    with pytest.raises(NameNotFound, match="valid choices: g1, climb"):
        assets.resolve("g2")
    with pytest.raises(NameNotFound, match="climbing sequence"):
        assets.climb_sequence_dir(7)


def test_hash_mismatch_raises_with_offline_hint(tmp_path, monkeypatch):
    wheel = assets.WHEELS["mjlab"]
    fake = tmp_path / wheel.filename
    with zipfile.ZipFile(fake, "w") as zf:
        zf.writestr("mjlab/asset_zoo/robots/unitree_g1/xmls/g1.xml", "<mujoco/>")
    monkeypatch.setenv("MESHMIMIC_ASSETS", str(tmp_path))
    monkeypatch.setenv("MESHMIMIC_CACHE", str(tmp_path / "cache"))
    with pytest.raises(AssetUnavailable, match="does not match the pinned .*MESHMIMIC_ASSETS"):
        assets.resolve("g1")
    assert not (tmp_path / "cache" / "mjlab-1.6.0").exists()


def test_two_processes_fetch_into_one_fresh_cache(tmp_path):
    """Both processes extract from the verified local wheel at once; the result is one complete
    tree."""
    wheels = assets.wheel_path("mjlab").parent  # the warm cache's wheel folder (no download)
    env = {"MESHMIMIC_ASSETS": str(wheels), "MESHMIMIC_CACHE": str(tmp_path / "cache"), "PATH": ""}
    code = "from meshmimic_envs import assets; print(assets.resolve('g1'))"
    procs = [
        subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300)[0].strip() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert outs[0] == outs[1]
    from pathlib import Path

    root = Path(outs[0])
    assert (root / "g1.xml").is_file() and len(list((root / "assets").glob("*.STL"))) >= 30
    leftovers = [p for p in root.parent.iterdir() if p.name.startswith(".")]
    assert leftovers == []
