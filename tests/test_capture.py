"""Capture bundles: synthetic rendering against the true geometry, save/load, malformed bundles,
CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from meshmimic_envs.capture import CaptureBundle
from meshmimic_envs.capture.synthetic import CameraCfg, climb_capture
from meshmimic_envs.errors import InvalidCapture, NameNotFound
from meshmimic_envs.reconstruct.backproject import pixel_rays

CAM = CameraCfg(width=160, height=120)


@pytest.fixture(scope="module")
def clean():
    return climb_capture(
        0, frames=(400, 560), fps=30, noise="none", scale=1.25, seed=3, cam=CAM, points_per_bone=24
    )


def test_noise_free_depth_lies_on_the_true_scene_and_body(clean):
    bundle, motion, terrain, truth = clean
    assert bundle.num_frames == motion.num_frames == 40
    assert truth["scale"] == pytest.approx(1 / 1.25)
    rays = pixel_rays(bundle.intrinsics, *bundle.image_size)
    t = 7
    d = bundle.depth[t] * truth["scale"]  # metres
    pose = truth["cam_to_world"][t]
    bg = (d > 0) & ~bundle.mask[t]
    pts = (rays[bg] * d[bg][:, None]) @ pose[:3, :3].T + pose[:3, 3]
    assert np.abs(terrain.sdf(pts)[0]).max() < 1e-4  # depth is the exact z-depth of the scene
    # the given pose is the true one with translation in scene units (no jitter without noise)
    np.testing.assert_allclose(
        bundle.cam_to_world[t, :3, 3] * truth["scale"], pose[:3, 3], atol=1e-9
    )
    # pixels that hit nothing (the sky above the horizon) are masked as 0, never the far plane
    assert (bundle.depth[t] == 0).any() and bundle.depth.max() * truth["scale"] < 0.99 * CAM.far
    assert bundle.mask[t].sum() > 30
    # keypoints are the projections of the joints the bundle names
    idx = [bundle.joint_names.index(n) for n in bundle.keypoint_joints]
    uvw = bundle.joints_cam[t, idx] @ bundle.intrinsics.T
    np.testing.assert_allclose(uvw[:, :2] / uvw[:, 2:], bundle.keypoints_2d[t], atol=1e-9)


def test_corruptions_are_applied():
    bundle, motion, _, truth = climb_capture(
        1, frames=(0, 240), fps=30, noise="high", seed=5, cam=CAM, points_per_bone=8
    )
    assert 0.6 <= 1 / truth["scale"] <= 1.6
    assert np.abs(truth["ray_error"]).max() > 0.05
    conf = bundle.keypoint_conf[bundle.frame_valid]
    assert ((conf > 0) & (conf < 0.7)).any() and (conf == 0).any()
    assert bundle.metadata["noise"] == "high"
    # camera jitter: the given rotation differs from the true one
    v = bundle.frame_valid
    assert np.abs(bundle.cam_to_world[v, :3, :3] - truth["cam_to_world"][v, :3, :3]).max() > 1e-4


def test_save_load_round_trip(clean, tmp_path):
    from meshmimic_envs.capture import save_synthetic_truth

    bundle, motion, terrain, truth = clean
    bundle.save(tmp_path / "b")
    save_synthetic_truth(tmp_path / "b", motion, terrain, truth)
    back = CaptureBundle.load(tmp_path / "b")
    np.testing.assert_array_equal(back.depth, bundle.depth)
    np.testing.assert_array_equal(back.mask, bundle.mask)
    np.testing.assert_allclose(back.surface_cam, bundle.surface_cam)
    assert back.keypoint_joints == bundle.keypoint_joints and back.parts == bundle.parts
    assert back.surface_part_names == bundle.surface_part_names
    assert back.truth is not None and back.truth.scale == pytest.approx(truth["scale"])
    np.testing.assert_allclose(back.truth.motion().positions, motion.positions)


def _write(tmp_path, bundle, **changes):
    folder = tmp_path / "bad"
    bundle.save(folder)
    with np.load(folder / "frames.npz") as z:
        arrays = dict(z)
    for key, val in changes.items():
        if val is None:
            arrays.pop(key)
        else:
            arrays[key] = val
    np.savez(folder / "frames.npz", **arrays)
    return folder


def test_malformed_bundles_name_the_field(clean, tmp_path):
    bundle = clean[0]
    with pytest.raises(InvalidCapture, match="'keypoints_2d' is missing"):
        CaptureBundle.load(_write(tmp_path, bundle, keypoints_2d=None))
    with pytest.raises(InvalidCapture, match="field 'mask' has shape"):
        CaptureBundle.load(_write(tmp_path, bundle, mask=bundle.mask[:, :10]))
    bad = bundle.joints_cam.copy()
    bad[3, 0, 0] = np.nan
    with pytest.raises(
        InvalidCapture, match="field 'joints_cam' has non-finite values in valid frame 3"
    ):
        CaptureBundle.load(_write(tmp_path, bundle, joints_cam=bad))
    rot = bundle.cam_to_world.copy()
    rot[2, :3, :3] *= 2
    with pytest.raises(InvalidCapture, match="'cam_to_world' rotation of frame 2"):
        CaptureBundle.load(_write(tmp_path, bundle, cam_to_world=rot))
    with pytest.raises(InvalidCapture, match="'keypoint_conf' must lie in"):
        CaptureBundle.load(_write(tmp_path, bundle, keypoint_conf=bundle.keypoint_conf + 2))
    with pytest.raises(InvalidCapture, match="'frame_valid' marks every frame"):
        CaptureBundle.load(
            _write(tmp_path, bundle, frame_valid=np.zeros(bundle.num_frames, np.uint8))
        )
    folder = _write(tmp_path, bundle)
    header = json.loads((folder / "bundle.json").read_text())
    header["intrinsics"] = [[0, 0, 1], [0, 1, 1], [0, 0, 1]]
    (folder / "bundle.json").write_text(json.dumps(header))
    with pytest.raises(InvalidCapture, match="field 'intrinsics' is not a pinhole"):
        CaptureBundle.load(folder)
    del header["fps"]
    (folder / "bundle.json").write_text(json.dumps(header))
    with pytest.raises(InvalidCapture, match="field 'fps' is missing"):
        CaptureBundle.load(folder)
    (folder / "bundle.json").unlink()
    with pytest.raises(InvalidCapture, match="'bundle.json' is missing"):
        CaptureBundle.load(folder)


def test_cli_synth_writes_bundle_and_truth(tmp_path):
    from meshmimic_envs.cli import main

    out = tmp_path / "cap"
    rc = main(
        [
            "capture",
            "synth",
            "--sequence",
            "climb/2",
            "--out",
            str(out),
            "--frames",
            "600:640",
            "--fps",
            "30",
            "--scale",
            "0.8",
            "--noise",
            "low",
            "--width",
            "96",
            "--height",
            "72",
        ]
    )
    assert rc == 0
    for name in (
        "bundle.json",
        "frames.npz",
        "truth/motion.npz",
        "truth/terrain.obj",
        "truth/truth.npz",
    ):
        assert (out / name).is_file(), name
    from meshmimic_envs.human import HumanMotion

    truth = HumanMotion.load(out / "truth" / "motion.npz")
    assert truth.positions.shape == (10, 53, 3) and truth.fps == 30
    assert CaptureBundle.load(out).truth.scale == pytest.approx(1.25)
    from meshmimic_envs.capture.cli import parse_sequence

    with pytest.raises(NameNotFound, match="unknown sequence 'cmu/1'.*climb/0"):
        parse_sequence("cmu/1")
    assert main(["capture", "synth", "--sequence", "cmu/1", "--out", str(out)]) == 2
