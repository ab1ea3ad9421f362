"""Atomic folder swaps: scenes, policy bundles and LeRobot datasets write through ``atomic_dir``."""

import os
import stat

import pytest

from meshmimic_envs import atomic


def _tree(folder):
    files = (p for p in folder.rglob("*") if p.is_file())
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in files}


@pytest.mark.parametrize("exchange", [True, False])
def test_atomic_dir_replaces_the_folder_as_a_whole(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(atomic, "_exchange", lambda a, b: False)
    target = tmp_path / "scene"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with atomic.atomic_dir(target) as tmp:
        assert tmp.parent == tmp_path and not any(tmp.iterdir())
        (tmp / "sub").mkdir()
        (tmp / "sub" / "new.txt").write_text("new")
        assert (target / "old.txt").read_text() == "old"  # readers still see the old folder
    assert _tree(target) == {"sub/new.txt": b"new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene"]  # no temp or old folder left
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o777 & ~umask  # not mkdtemp's private 0o700
    assert stat.S_IMODE((target / "sub" / "new.txt").stat().st_mode) == 0o666 & ~umask


def test_atomic_dir_failure_leaves_the_old_folder_untouched(tmp_path):
    target = tmp_path / "bundle"
    target.mkdir()
    (target / "policy.onnx").write_bytes(b"\x00old")
    before = _tree(target)
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic.atomic_dir(target) as tmp:
            (tmp / "policy.onnx").write_bytes(b"half")
            raise RuntimeError("disk full")
    assert _tree(target) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bundle"]


def test_atomic_dir_creates_a_new_folder_and_its_parents(tmp_path):
    target = tmp_path / "a" / "b" / "ds"
    with atomic.atomic_dir(target) as tmp:
        (tmp / "x").write_text("1")
    assert _tree(target) == {"x": b"1"}
