"""Clips: forward kinematics, round trips, validation errors, resampling, mjlab motion I/O."""

import numpy as np
import pytest

from meshmimic_envs.clips import (
    Clip,
    clip_from_qpos,
    export_mjlab_motion,
    import_mjlab_motion,
    qpos_from_clip,
)
from meshmimic_envs.clips.resample import resample_clip
from meshmimic_envs.errors import InvalidClip, MeshMimicError
from meshmimic_envs.robots import g1


@pytest.fixture(scope="module")
def walking_qpos():
    """3 s at 30 Hz: the root moves at 0.5 m/s along x and yaws at 0.4 rad/s; the left hip
    swings."""
    t = np.arange(90) / 30.0
    q = np.tile(g1.default_qpos(), (len(t), 1))
    q[:, 0] = 0.5 * t
    q[:, 3], q[:, 6] = np.cos(0.2 * t), np.sin(0.2 * t)
    q[:, 7] += 0.3 * np.sin(2.0 * t)
    return q


@pytest.fixture(scope="module")
def clip(walking_qpos):
    contacts = np.zeros((90, 4), dtype=bool)
    contacts[:45, 0] = True
    return clip_from_qpos(walking_qpos, 30.0, contacts=contacts, terrain_id="flat", source="test")


def test_fk_known_answers(clip, walking_qpos):
    assert clip.body_pos_w.shape == (90, 30, 3) and clip.body_names[0] == "pelvis"
    np.testing.assert_allclose(clip.body_pos_w[:, 0], walking_qpos[:, :3], atol=1e-12)
    np.testing.assert_allclose(clip.body_quat_w[:, 0], walking_qpos[:, 3:7], atol=1e-12)
    # constant yaw rate 0.4 rad/s about z, forward speed 0.5 m/s (exact for central differences of
    # linear motion)
    np.testing.assert_allclose(clip.body_ang_vel_w[1:-1, 0], [[0, 0, 0.4]] * 88, atol=1e-9)
    np.testing.assert_allclose(clip.body_lin_vel_w[1:-1, 0], [[0.5, 0, 0]] * 88, atol=1e-9)
    np.testing.assert_allclose(
        clip.joint_vel[1:-1, 0], 0.6 * np.cos(2 * np.arange(1, 89) / 30), atol=2e-3
    )
    np.testing.assert_allclose(qpos_from_clip(clip), walking_qpos, atol=1e-12)


# the BeyondMimic/mjlab motion keys, written out (the known answer the clip formats must keep)
MJLAB_MOTION_KEYS = (
    "joint_pos",
    "joint_vel",
    "body_pos_w",
    "body_quat_w",
    "body_lin_vel_w",
    "body_ang_vel_w",
)


def test_round_trip(clip, tmp_path):
    back = Clip.load(clip.save(tmp_path / "clip.npz"))
    for name in (*MJLAB_MOTION_KEYS, "contacts"):
        np.testing.assert_array_equal(getattr(back, name), getattr(clip, name))
    assert back.joint_names == g1.JOINT_NAMES and back.contact_names == g1.CONTACT_NAMES
    assert back.terrain_id == "flat" and back.source == "test" and back.fps == 30.0


def test_resample_to_50hz(clip):
    r = resample_clip(clip, 50.0)
    assert r.fps == 50.0 and r.num_frames == 149  # 2.9667 s * 50 + 1
    # t = 0 and t = 0.6 s are frames (0, 30) at 50 Hz and (0, 18) at 30 Hz
    np.testing.assert_allclose(r.body_pos_w[[0, 30]], clip.body_pos_w[[0, 18]], atol=1e-9)
    np.testing.assert_allclose(r.body_ang_vel_w[5:-5, 0], [[0, 0, 0.4]] * (149 - 10), atol=1e-9)
    assert r.contacts[:74, 0].all() and not r.contacts[76:, 0].any()


def test_mjlab_round_trip(clip, tmp_path):
    back = import_mjlab_motion(export_mjlab_motion(clip, tmp_path / "motion.npz"))
    np.testing.assert_allclose(back.body_pos_w, clip.body_pos_w, atol=1e-5)
    np.testing.assert_allclose(back.joint_pos, clip.joint_pos, atol=1e-6)
    assert back.fps == 30.0 and back.body_names == clip.body_names
    with np.load(tmp_path / "motion.npz") as z:
        assert set(z.files) == {"fps", *MJLAB_MOTION_KEYS}


def _with(clip, **kw):
    from dataclasses import replace

    return replace(clip, **kw)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("fps", 0.0, "fps must be > 0"),
        ("joint_pos", np.zeros((90, 28)), r"joint_pos has shape \(90, 28\), expected \(90, 29\)"),
        ("body_pos_w", np.zeros((89, 30, 3)), r"body_pos_w has shape \(89, 30, 3\)"),
        ("body_lin_vel_w", np.full((90, 30, 3), np.nan), "body_lin_vel_w has non-finite values"),
        ("body_quat_w", np.tile([1.0, 0.1, 0, 0], (90, 30, 1)), "body_quat_w is not unit"),
        ("contacts", np.zeros((90, 3), dtype=bool), r"contacts has shape \(90, 3\)"),
    ],
)
def test_validation_errors_name_the_field(clip, field, value, match):
    with pytest.raises(InvalidClip, match=match):
        _with(clip, **{field: value}).validate()


def test_joint_limit_violation_named(clip):
    pos = clip.joint_pos.copy()
    pos[7, 3] = 3.5  # left knee beyond its 2.8798 rad limit
    with pytest.raises(InvalidClip, match="'left_knee_joint' is 3.5000 rad at frame 7"):
        _with(clip, joint_pos=pos).validate(joint_limits=g1.joint_limits())


def test_bad_files(clip, tmp_path):
    with pytest.raises(InvalidClip, match="no such clip file"):
        Clip.load(tmp_path / "nope.npz")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"garbage")
    with pytest.raises(InvalidClip, match="corrupt.npz: not a readable clip"):
        Clip.load(corrupt)
    partial = tmp_path / "partial.npz"
    np.savez(partial, fps=30.0, joint_pos=clip.joint_pos)
    with pytest.raises(InvalidClip, match="partial.npz: field 'joint_vel' is missing"):
        Clip.load(partial)
    with pytest.raises(InvalidClip, match=r"qpos has shape \(10, 35\)"):
        clip_from_qpos(np.zeros((10, 35)), 30.0)
    nan = np.tile(g1.default_qpos(), (5, 1))
    nan[3, 10] = np.nan
    with pytest.raises(InvalidClip, match="non-finite values .*frame 3"):
        clip_from_qpos(nan, 30.0)
    assert issubclass(InvalidClip, MeshMimicError)


def test_failed_save_keeps_existing_file(clip, tmp_path):
    path = clip.save(tmp_path / "clip.npz")
    before = path.read_bytes()
    with pytest.raises(InvalidClip):
        _with(clip, fps=-1.0).save(path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["clip.npz"]


def test_body_velocities_agree_with_finite_differences_and_mujoco(clip):
    """Clip body velocities come from MuJoCo's velocity kinematics; they agree with finite
    differences of the body positions and orientations to O(dt^2) for this smooth motion."""
    from meshmimic_envs.clips.kinematics import angular_velocity_w, finite_difference

    dt = 1.0 / clip.fps
    fd_lin = finite_difference(clip.body_pos_w, dt)[2:-2]
    fd_ang = angular_velocity_w(clip.body_quat_w, dt)[2:-2]
    np.testing.assert_allclose(clip.body_lin_vel_w[2:-2], fd_lin, atol=5e-3)
    np.testing.assert_allclose(clip.body_ang_vel_w[2:-2], fd_ang, atol=5e-3)


def test_atomic_path_keeps_the_old_file_when_writing_fails(tmp_path):
    from meshmimic_envs.atomic import atomic_path, write_json_atomic

    target = write_json_atomic(tmp_path / "a.json", {"v": 1})
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    assert target.read_text() == '{\n  "v": 1\n}\n'
    assert target.stat().st_mode & 0o044  # readable by others like any new file (not 0600)
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]
