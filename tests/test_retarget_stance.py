"""Issue 20, the retargeting half: the robot-side stance measure (what the physics will see), the
marker-to-sole offset of the human's feet, and a run that finds no contacts saying so."""

from __future__ import annotations

import json

import numpy as np
import pytest

from meshmimic_envs import cli
from meshmimic_envs.retarget import RetargetCfg
from meshmimic_envs.retarget.metrics import (
    STANCE_DISTANCE,
    robot_stance,
    scene_model,
    stance_metrics,
)
from meshmimic_envs.robots import g1
from meshmimic_envs.terrain import Terrain


@pytest.fixture(scope="module")
def flat_model():
    return scene_model(Terrain.flat(name="flat"))


def _standing_qpos(model) -> np.ndarray:
    """The default stance with its lowest foot geom exactly on the floor (z = 0)."""
    q = g1.default_qpos()
    clear = robot_stance(q[None], 50.0, model)["clearance"][0]
    q[2] -= clear.min()
    return q


def test_stance_measure_known_answers(flat_model):
    q = _standing_qpos(flat_model)
    # standing still: both feet in stance, no speed, no penetration
    rep = robot_stance(np.repeat(q[None], 5, axis=0), 50.0, flat_model)
    assert rep["stance"].all() and np.allclose(rep["step_speed"], 0.0, atol=1e-9)
    assert rep["penetration"].max() < 1e-9
    # the whole robot sliding 2 cm per frame at 50 Hz: every stance step at 1 m/s
    moving = np.repeat(q[None], 5, axis=0)
    moving[:, 0] += 0.02 * np.arange(5)
    m = stance_metrics(moving, 50.0, flat_model)
    assert m["stance_steps"] == 8  # 4 steps x 2 feet
    assert m["stance_speed_mean_cm_s"] == pytest.approx(100.0, rel=1e-6)
    assert m["stance_fast_fraction"] == 1.0
    # lifted 1 mm more than the stance distance: no stance, and that is not a perfect score
    lifted = q.copy()
    lifted[2] += STANCE_DISTANCE + 0.001
    m = stance_metrics(np.repeat(lifted[None], 3, axis=0), 50.0, flat_model)
    assert m["stance_steps"] == 0 and m["stance_speed_mean_cm_s"] is None
    assert "stance_speed" in m["not_measured"]
    # sunk 2 cm into the floor: 2 cm of penetration (a plane: the capsules' ends are exact)
    sunk = q.copy()
    sunk[2] -= 0.02
    assert stance_metrics(sunk[None], 50.0, flat_model)["penetration_max_cm"] == pytest.approx(
        2.0, abs=1e-6
    )


def _climb_dir(i: int):
    from meshmimic_envs import assets
    from meshmimic_envs.errors import AssetUnavailable

    try:
        return assets.climb_motion_file(i), assets.climb_box_files(i)
    except AssetUnavailable as exc:
        pytest.skip(str(exc))


def _one_obj(files, path, scale=1.0):
    import trimesh

    mesh = trimesh.util.concatenate([trimesh.load(f, force="mesh") for f in files])
    mesh.apply_scale(scale)
    mesh.export(path)
    return path


def _retarget_cli(capsys, *args):
    rc = cli.main(["retarget", *map(str, args), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr()
    return json.loads(out.out), out.err


def test_cli_on_a_climbing_npy_finds_the_standing_feet(tmp_path, capsys):
    """Sequence 3 (its lowest joint 7.8 cm above the floor while standing) on its boxes scaled
    0.74 as one OBJ: the sole offset is estimated, the standing feet are contacts, the robot's feet
    stand on the floor; told there is no offset, the run says loudly that it measures nothing."""
    motion, boxes = _climb_dir(3)
    obj = _one_obj(boxes, tmp_path / "boxes.obj", 0.74)
    m, err = _retarget_cli(
        capsys,
        "--motion",
        motion,
        "--terrain",
        obj,
        "--out",
        tmp_path / "a.npz",
        "--frames",
        "0:45",
    )
    ground = m["sole_offset"]["per_surface"]["ground"]
    assert 0.02 < ground["sole_offset_m"] < 0.05  # toe rest 6.6 cm against the 3 cm assumed
    assert m["human_contacts"] > 30 and m["contact_preservation_feet"] > 0.9
    assert m["robot_stance"]["stance_steps"] > 30 and m["warnings"] == []
    assert m["robot_stance"]["stance_speed_mean_cm_s"] < 4.0
    assert "WARNING" not in err
    # without the offset: no contact label, and a loud warning instead of perfect metrics; the
    # standing feet (still, near the floor) are pulled onto it all the same
    m, err = _retarget_cli(
        capsys,
        "--motion",
        motion,
        "--terrain",
        obj,
        "--out",
        tmp_path / "b.npz",
        "--frames",
        "0:45",
        "--sole-offset",
        "0",
    )
    assert m["human_contacts"] == 0 and m["contact_preservation"] is None
    assert len(m["warnings"]) == 1 and m["robot_stance"]["stance_steps"] > 30
    assert m["standing"]["hover_fraction"] < 0.1
    assert "meshmimic retarget: WARNING: the human's feet are still" in err
    assert "the clip floats" not in err and "hover" not in err


def test_cli_on_sequence_2_walking_between_its_two_boxes(tmp_path, capsys):
    motion, boxes = _climb_dir(2)
    m, _ = _retarget_cli(
        capsys,
        "--motion",
        motion,
        "--terrain",
        *boxes,
        "--out",
        tmp_path / "a.npz",
        "--frames",
        "0:60",
    )  # 2 s at 30 Hz of walking on the floor
    assert m["human_contacts"] > 40 and m["warnings"] == []
    assert m["robot_stance"]["stance_steps"] > 40
    assert m["robot_stance"]["stance_speed_mean_cm_s"] < 4.0


def test_a_humanmotion_npz_gets_the_same_contacts_as_its_npy(tmp_path):
    from meshmimic_envs.human.files import load_motion_file
    from meshmimic_envs.retarget.retarget import retarget_detailed

    motion, boxes = _climb_dir(3)
    npy = load_motion_file(motion)
    npy.save(tmp_path / "m.npz")
    npz = load_motion_file(tmp_path / "m.npz")
    terrain = Terrain.from_mesh_files(boxes)
    cfg = RetargetCfg(iters_per_frame=1, first_frame_iters=5)
    a = retarget_detailed(npy, terrain, cfg, frames=(0, 20))
    b = retarget_detailed(npz, terrain, cfg, frames=(0, 20))
    assert a.human_contacts[:, :2].any()
    assert np.array_equal(a.human_contacts, b.human_contacts)
    assert np.array_equal(a.sole_offset, b.sole_offset)


def test_cmu_bvh_walk_has_no_offset_and_stands(tmp_path, capsys):
    from meshmimic_envs.assets import cmu_dir
    from meshmimic_envs.errors import AssetUnavailable

    try:
        bvh = cmu_dir() / "cmu_07_01_walk_30fps.bvh"
    except AssetUnavailable as exc:
        pytest.skip(str(exc))
    flat = Terrain.flat(name="flat")
    flat.save(tmp_path / "flat")
    m, _ = _retarget_cli(
        capsys,
        "--motion",
        bvh,
        "--terrain",
        tmp_path / "flat",
        "--out",
        tmp_path / "w.npz",
        "--frames",
        "0:30",
    )
    # the CMU skeleton's toe joints rest on the floor: nothing to correct
    assert m["sole_offset"]["per_surface"]["ground"]["sole_offset_m"] == 0.0
    assert m["human_contacts"] > 20 and m["warnings"] == []
    assert m["robot_stance"]["stance_fast_fraction"] <= 0.1


def test_sole_offset_config_is_checked():
    from meshmimic_envs.errors import InvalidConfig

    with pytest.raises(InvalidConfig, match="sole_offset must be in"):
        RetargetCfg(sole_offset=-0.01)


@pytest.mark.parametrize("value", [float("nan"), -0.1, float("inf")])
def test_stance_pull_speed_config_is_checked(value):
    from meshmimic_envs.errors import InvalidConfig

    with pytest.raises(InvalidConfig, match="stance_pull_speed must be a finite speed >= 0"):
        RetargetCfg(stance_pull_speed=value)
    assert RetargetCfg(stance_pull_speed=0.0).stance_pull_speed == 0.0  # 0: off
