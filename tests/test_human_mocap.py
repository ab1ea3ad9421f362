"""HumanMotion and the real 53-joint climbing mocap."""

import numpy as np
import pytest

from meshmimic_envs.errors import InvalidMotion, MeshMimicError, NameNotFound
from meshmimic_envs.human import BODY_PARTS, MOCAP53_JOINTS, HumanMotion, load_climb, load_mocap_npy

EXPECTED_FRAMES = {0: 2801, 1: 2423, 2: 3011, 3: 2401, 4: 2303}


@pytest.mark.parametrize("index", range(5))
def test_each_climbing_sequence_loads(index):
    m = load_climb(index)
    assert m.positions.shape == (EXPECTED_FRAMES[index], 53, 3)
    assert m.fps == 120.0 and len(MOCAP53_JOINTS) == 53
    assert set(m.parts) == set(BODY_PARTS)
    # z up, metres: the head is about 1.5-1.7 m above the feet of a standing adult in the first
    # frame
    head, toe = m.part("head")[0], m.part("left_toe")[0]
    assert 1.3 < head[2] - toe[2] < 1.9
    assert "Apache-2.0" in m.source


def test_motion_save_load_round_trip(tmp_path):
    m = load_climb(1).slice(0, 240, 4)
    assert m.fps == 30.0 and m.num_frames == 60
    back = HumanMotion.load(m.save(tmp_path / "m.npz"))
    np.testing.assert_array_equal(back.positions, m.positions)
    assert back.joint_names == m.joint_names and back.parts == m.parts and back.fps == 30.0


def test_resample_keeps_endpoints():
    m = load_climb(0).slice(0, 121)
    r = m.resample(30.0)
    assert r.num_frames == 31
    np.testing.assert_allclose(r.positions[[0, -1]], m.positions[[0, -1]], atol=1e-12)


def test_nan_wrong_count_unknown_name(tmp_path):
    pos = np.zeros((4, 2, 3))
    pos[2, 1, 0] = np.nan
    with pytest.raises(InvalidMotion, match="non-finite values .*frame 2, joint 'b'"):
        HumanMotion(("a", "b"), pos, 30.0)
    with pytest.raises(InvalidMotion, match="3 joints but joint_names has 2"):
        HumanMotion(("a", "b"), np.zeros((4, 3, 3)), 30.0)
    with pytest.raises(InvalidMotion, match="fps must be > 0"):
        HumanMotion(("a",), np.zeros((4, 1, 3)), 0.0)
    with pytest.raises(NameNotFound, match="unknown joint 'c'.*valid choices: a, b"):
        HumanMotion(("a", "b"), np.zeros((4, 2, 3)), 30.0).joint("c")
    with pytest.raises(NameNotFound, match="body part"):
        HumanMotion(("a",), np.zeros((4, 1, 3)), 30.0, parts={"tail": "a"})
    bad = tmp_path / "wrong.npy"
    np.save(bad, np.zeros((10, 52, 3)))
    with pytest.raises(InvalidMotion, match=r"wrong.npy: joint positions have shape \(10, 52, 3\)"):
        load_mocap_npy(bad)


def test_corrupt_files_raise_meshmimic_errors(tmp_path):
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 this is not a zip")
    with pytest.raises(InvalidMotion, match="corrupt.npz: not a readable motion"):
        HumanMotion.load(corrupt)
    missing = tmp_path / "missing.npz"
    np.savez(missing, positions=np.zeros((2, 1, 3)), fps=30.0)
    with pytest.raises(InvalidMotion, match="field 'joint_names' is missing"):
        HumanMotion.load(missing)
    assert issubclass(InvalidMotion, MeshMimicError)
