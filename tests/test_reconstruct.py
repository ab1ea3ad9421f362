"""Reconstruction: exact recovery on noise-free data, finite-difference gradients of every loss,
lower loss and error on noisy data, metrics' invariances, the CLI end to end."""

from __future__ import annotations

import dataclasses
import importlib
import json

import numpy as np
import pytest
import torch

from meshmimic_envs.capture import save_synthetic_truth
from meshmimic_envs.capture.synthetic import CameraCfg, climb_capture
from meshmimic_envs.reconstruct import LEGACY_SETTINGS, ReconstructCfg, reconstruct
from meshmimic_envs.reconstruct.align import align, facing_mask
from meshmimic_envs.reconstruct.losses import LOSSES, Problem, huber
from meshmimic_envs.reconstruct.metrics import kabsch, w_mpjpe

rec = importlib.import_module("meshmimic_envs.reconstruct.reconstruct")
CAM = CameraCfg(width=160, height=120)


@pytest.fixture(scope="module")
def clean():
    return climb_capture(
        0, frames=(400, 640), fps=30, noise="none", scale=1.3, seed=1, cam=CAM, points_per_bone=48
    )


def test_alignment_recovers_scale_and_translations_exactly(clean):
    """With exact correspondences available (person points = the true facing body points in scene
    units), the alignment's minimum is the truth: s and every tau_t to numerical tolerance."""
    bundle, _, _, truth = clean
    s_true = truth["scale"]
    v = np.flatnonzero(bundle.frame_valid)
    rng = np.random.default_rng(0)
    pelvis = bundle.joints_cam[:, bundle.joint_names.index(bundle.parts["pelvis"])]
    ray = pelvis / np.linalg.norm(pelvis, axis=1, keepdims=True)
    err = rng.normal(0, 0.15, len(ray))[:, None] * ray  # metres along the viewing ray
    moved = dataclasses.replace(
        bundle,
        joints_cam=bundle.joints_cam + err[:, None],
        surface_cam=bundle.surface_cam + err[:, None],
        truth=None,
    )
    cfg = ReconstructCfg(align_outer_iters=8, lbfgs_iters=40)
    pb = rec.build_problem(moved, v, cfg)
    fac = (
        facing_mask(bundle.surface_cam[v], bundle.surface_normals_cam[v], 50)
        & bundle.surface_valid[v]
    )
    person = [bundle.surface_cam[t][fac[i]] / s_true for i, t in enumerate(v)]
    body = [moved.surface_cam[t][fac[i]] for i, t in enumerate(v)]
    tau, s = align(pb, body, person, np.zeros((len(v), 3)), 1.03 * s_true, cfg)
    assert s == pytest.approx(s_true, rel=1e-6)
    np.testing.assert_allclose(tau, -err[v], atol=1e-5)


@pytest.mark.parametrize("legacy", [True, False], ids=["depth_ratio+align", "default"])
def test_noise_free_render_recovers_metric_scale_and_world_motion(clean, legacy):
    bundle, motion, _, truth = clean
    cfg = ReconstructCfg(**(LEGACY_SETTINGS if legacy else {}))
    out, _, report = reconstruct(bundle, cfg, mode="align")
    # the Chamfer between sampled body points and 160x120 depth pixels leaves a discretisation floor
    assert report["scale"] / truth["scale"] - 1 == pytest.approx(0, abs=5e-3)
    root = np.linalg.norm(out.part("pelvis") - motion.part("pelvis"), axis=1)
    assert root.mean() < 0.015
    if legacy:  # the depth-ratio start is off: the alignment stage recovered the scale
        assert report["scale_init"] != pytest.approx(truth["scale"], rel=1e-3)


def _small_problem(seed=0):
    """Four frames of random cameras looking at a body ~3 m away, one box as the scene."""
    from scipy.spatial.transform import Rotation

    from meshmimic_envs.terrain import Box, Terrain

    rng = np.random.default_rng(seed)
    v = 4
    rot = Rotation.random(v, random_state=seed).as_matrix()
    pos = rng.normal(0, 1, (v, 3))
    k = np.array([[200.0, 0, 80], [0, 200, 60], [0, 0, 1]])
    kp_cam = rng.normal(0, 0.3, (v, 6, 3)) + [0, 0, 3]
    terrain = Terrain.from_boxes([Box(center=(0, 0, 0.5), half_extents=(0.6, 0.6, 0.5))])
    # penetration / foot points: world targets inside (and near) the box, expressed in the camera
    # frames
    target = rng.uniform([-0.4, -0.4, 0.6], [0.4, 0.4, 0.95], (v, 5, 3))
    q_pen = np.einsum("vji,vnj->vni", rot, target - pos[:, None])
    t = lambda x, dt=torch.float64: torch.as_tensor(np.asarray(x), dtype=dt)  # noqa: E731
    pb = Problem(
        intrinsics=t(k),
        cam_rot=t(rot),
        cam_pos=t(pos),
        times=t([0.0, 0.1, 0.2, 0.35]),
        kp_cam=t(kp_cam),
        kp_2d=t(rng.normal([80, 60], 20, (v, 6, 2))),
        kp_conf=t(rng.uniform(0.2, 1, (v, 6))),
        smooth_cam=t(kp_cam[:, :3]),
    )
    m = 12
    pb.ch_frame = t(rng.integers(0, v, m), torch.long)
    pb.ch_body = t(rng.normal(0, 0.3, (m, 3)) + [0, 0, 3])
    pb.ch_scene = t(pb.ch_body.numpy() / 1.1 + rng.normal(0, 0.03, (m, 3)))
    pb.ch_dir = t(np.arange(m) % 2, torch.long)
    pb.ct_frame = t(rng.integers(0, v, 7), torch.long)
    pb.ct_body = t(rng.normal(0, 0.3, (7, 3)) + [0, 0, 3])
    pb.ct_scene_w = t(rng.normal(0, 1, (7, 3)))
    pb.ct_gap = t(np.full(7, 0.01))
    normals = rng.normal(0, 1, (7, 3))
    normals[4:] = 0.0  # pairs without a scene normal fall back to the point distance
    pb.ct_normal = t(normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12))
    pb.pen_frame = t(np.repeat(np.arange(v), 5), torch.long)
    pb.pen_body = t(q_pen.reshape(-1, 3))
    pb.ft_frame = t(np.arange(v), torch.long)
    pb.ft_body = t(q_pen[:, 0])
    pb.fs_frame_a, pb.fs_frame_b = t([0, 1, 2], torch.long), t([1, 2, 3], torch.long)
    pb.fs_body_a, pb.fs_body_b = t(q_pen[:3, 1]), t(q_pen[1:, 1])
    pb.sdf, pb.sdf_scale = terrain.sdf, 1.05
    return pb


@pytest.mark.parametrize("name", sorted(LOSSES))
def test_loss_gradient_matches_finite_differences(name):
    pb = _small_problem()
    cfg = ReconstructCfg(chamfer_huber=0.5, pen_huber=0.05)
    rng = np.random.default_rng(1)
    tau = torch.tensor(rng.normal(0, 0.02, (4, 3)), dtype=torch.float64, requires_grad=True)
    s = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
    fn = LOSSES[name]
    assert float(fn(tau, s, pb, cfg)) > 0  # the term is active at this point
    assert torch.autograd.gradcheck(
        lambda a, b: fn(a, b, pb, cfg), (tau, s), eps=1e-6, atol=1e-5, rtol=1e-4
    )


def test_huber_is_quadratic_then_linear():
    x = torch.tensor([0.5, 2.0, -3.0], dtype=torch.float64)
    np.testing.assert_allclose(huber(x, 1.0).numpy(), [0.25, 3.0, 5.0])  # x^2; 1*(2*2-1); 1*(6-1)


def test_metrics_are_invariant_to_rigid_motion():
    rng = np.random.default_rng(0)
    truth = rng.normal(size=(250, 5, 3))
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_euler("z", 40, degrees=True).as_matrix()
    moved = truth @ rot.T + [1.0, -2.0, 0.5]
    assert w_mpjpe(moved, truth) == pytest.approx(0, abs=1e-9)
    assert w_mpjpe(moved, truth, whole=True) == pytest.approx(0, abs=1e-9)
    r, t = kabsch(truth.reshape(-1, 3), moved.reshape(-1, 3))
    np.testing.assert_allclose(r, rot, atol=1e-9)
    # a drift that the first two frames cannot see counts in W-MPJPE but is partly aligned away in
    # WA
    drift = truth + np.linspace(0, 0.3, 250)[:, None, None] * [1, 0, 0]
    assert w_mpjpe(drift, truth) > w_mpjpe(drift, truth, whole=True) > 0


def test_noisy_capture_lower_loss_and_error_end_to_end(tmp_path):
    from meshmimic_envs.cli import main

    bundle, motion, terrain, truth = climb_capture(
        0, frames=(400, 640), fps=30, noise="medium", seed=2, cam=CAM, points_per_bone=48
    )
    bundle.save(tmp_path / "cap")
    save_synthetic_truth(tmp_path / "cap", motion, terrain, truth)
    assert main(["reconstruct", str(tmp_path / "cap"), "--out", str(tmp_path / "rec")]) == 0
    report = json.loads((tmp_path / "rec" / "report.json").read_text())
    assert report["loss_after"]["total"] < report["loss_before"]["total"]
    from meshmimic_envs.human import HumanMotion

    out = HumanMotion.load(tmp_path / "rec" / "motion.npz")
    assert out.positions.shape == motion.positions.shape and out.fps == 30
    assert (tmp_path / "rec" / "terrain.obj").is_file()
    # the raw input: initial scale, no translation (mode="raw" without its scene fit)
    v = np.flatnonzero(bundle.frame_valid)
    raw = rec.world_of(
        bundle.joints_cam[v], np.zeros((len(v), 3)), report["scale_init"], bundle.cam_to_world[v]
    )
    pelvis = bundle.joint_names.index(bundle.parts["pelvis"])
    raw_root = np.linalg.norm(raw[:, pelvis] - motion.positions[v, pelvis], axis=1).mean()
    full_root = np.linalg.norm(
        out.positions[v, pelvis] - motion.positions[v, pelvis], axis=1
    ).mean()
    assert full_root < 0.5 * raw_root
    assert w_mpjpe(out.positions[v], motion.positions[v]) < w_mpjpe(raw, motion.positions[v])
    assert abs(report["scale"] / truth["scale"] - 1) < 0.02
    assert report["metrics"]["root_error_m"] < 0.05
