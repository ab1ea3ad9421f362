"""``meshmimic retarget`` reads every motion format ``build-scene`` reads; metrics with nothing to
measure say so."""

from __future__ import annotations

import json

import numpy as np
import pytest

from meshmimic_envs import cli
from meshmimic_envs.errors import InvalidMotion
from meshmimic_envs.human.files import load_motion_file

WALK = "cmu_07_01_walk_30fps.bvh"


def _cmu():
    from meshmimic_envs.assets import cmu_dir
    from meshmimic_envs.errors import AssetUnavailable

    try:
        return cmu_dir()
    except AssetUnavailable as exc:
        pytest.skip(str(exc))


def test_retarget_cli_reads_a_bvh(tmp_path, capsys):
    from meshmimic_envs.scenes.scene import scene_folder

    out = tmp_path / "walk.npz"
    rc = cli.main(
        [
            "retarget",
            "--motion",
            str(_cmu() / WALK),
            "--terrain",
            str(scene_folder("Walk1")),
            "--out",
            str(out),
            "--frames",
            "0:8",
            "--no-progress",
        ]
    )
    assert rc == 0 and out.is_file()
    captured = capsys.readouterr()
    metrics = json.loads(captured.out)
    assert metrics["frames"] >= 8 and metrics["motion"].endswith(".bvh")
    # a walk: the hands touch nothing, so their preservation is not a score of 1.0
    assert metrics["contact_preservation_hands"] is None
    assert "contact_preservation_hands" in metrics["not_measured"]
    assert "warning: contact_preservation_hands not measured" in captured.err


def test_every_format_loads_the_same_motion(tmp_path):
    bvh = load_motion_file(_cmu() / WALK)
    bvh.save(tmp_path / "m.npz")
    again = load_motion_file(tmp_path / "m.npz")
    assert np.allclose(again.positions, bvh.positions) and again.fps == bvh.fps
    from meshmimic_envs.assets import climb_motion_file

    mocap = load_motion_file(climb_motion_file(0))
    assert mocap.num_frames > 100 and mocap.fps == pytest.approx(120.0)


def test_unknown_motion_format_names_the_valid_ones(tmp_path):
    bad = tmp_path / "walk.fbx"
    bad.write_bytes(b"")
    with pytest.raises(InvalidMotion, match=r"walk\.fbx.*\.bvh.*\.npy.*\.npz"):
        load_motion_file(bad)


def test_metrics_without_contacts_are_not_measured():
    from meshmimic_envs.retarget.metrics import retarget_metrics
    from meshmimic_envs.robots import g1
    from meshmimic_envs.terrain import Terrain

    qpos = np.tile(g1.default_qpos(), (5, 1))
    m = retarget_metrics(qpos, 30.0, Terrain.flat(), np.zeros((5, 4), dtype=bool))
    assert m["human_contacts"] == 0
    for key in ("contact_preservation", "contact_preservation_feet", "contact_preservation_hands"):
        assert m[key] is None and key in m["not_measured"]
    assert m["foot_sliding_fraction"] is None and "foot_sliding" in m["not_measured"]
    contacts = np.zeros((5, 4), dtype=bool)
    contacts[:, :2] = True  # standing: the feet are measured, the hands are not
    m = retarget_metrics(qpos, 30.0, Terrain.flat(), contacts)
    assert m["contact_preservation_feet"] is not None and m["contact_preservation"] is not None
    assert list(m["not_measured"]) == ["contact_preservation_hands"]
