"""The robust initial pose of the reconstruction (keypoint PnP, visible-pixel depth ratios), the
saturating penetration loss and the excess-penetration metric (issue 20)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.reconstruct import ReconstructCfg
from meshmimic_envs.reconstruct.align import depth_ratio_scale, keypoint_translations
from meshmimic_envs.reconstruct.losses import Problem, loss_pen

K = np.array([[207.8, 0.0, 159.5], [0.0, 207.8, 119.5], [0.0, 0.0, 1.0]])


def _bodies(v=200, seed=0):
    """``v`` frames of 17 joints of a 1.7 m body 3.5 m in front of the camera, and true shifts."""
    rng = np.random.default_rng(seed)
    joints = np.c_[
        rng.uniform(-0.25, 0.25, 17), np.linspace(-0.85, 0.85, 17), rng.normal(0, 0.1, 17)
    ]
    joints = np.broadcast_to(joints + [0.0, 0.0, 3.5], (v, 17, 3)).copy()
    shift = rng.normal(0, [0.05, 0.05, 0.2], (v, 3))  # the error along the ray is the large one
    cam = joints + shift[:, None]
    uv = cam @ K.T
    return joints, shift, uv[..., :2] / uv[..., 2:3], rng


def test_keypoint_translation_is_exact_without_noise_and_unbiased_with_it():
    joints, shift, kp, rng = _bodies()
    conf = np.ones(kp.shape[:2])
    tau, ok = keypoint_translations(joints, kp, conf, K)
    assert ok.all()
    np.testing.assert_allclose(tau, shift, atol=1e-8)
    # 4 px of keypoint noise: the linear (algebraic) form alone shrinks the distance by ~8 cm
    # here; Gauss-Newton on the pixel residual leaves a median bias of a few centimetres only
    noisy = kp + rng.normal(0, 4.0, kp.shape)
    tau, _ = keypoint_translations(joints, noisy, conf, K)
    assert abs(np.median(tau[:, 2] - shift[:, 2])) < 0.03
    lin, _ = keypoint_translations(joints, noisy, conf, K, iters=0)
    assert np.median(lin[:, 2] - shift[:, 2]) < -0.05


def test_keypoint_translation_needs_three_keypoints_and_resists_an_outlier():
    joints, shift, kp, _ = _bodies(v=3)
    conf = np.ones(kp.shape[:2])
    conf[0, 2:] = 0.0  # two keypoints only
    kp = kp.copy()
    kp[1, 5] += [35.0, -30.0]  # one outlier of 46 px
    tau, ok = keypoint_translations(joints, kp, conf, K)
    assert not ok[0] and np.all(tau[0] == 0)
    plain, _ = keypoint_translations(joints, kp, conf, K, huber_px=1e9)
    # Huber weights: the outlier moves the body less than in plain least squares (3.5 m away)
    assert np.linalg.norm(tau[1] - shift[1]) < min(0.08, np.linalg.norm(plain[1] - shift[1]))


def test_depth_ratio_scale_uses_only_points_on_person_pixels():
    # a fronto-parallel plate of body points 3 m away; depth in units of 1/0.8 m; the lower half
    # of the image is hidden (mask off, depth of a nearer occluder there)
    s_true = 0.8
    xs, ys = np.meshgrid(np.linspace(-0.3, 0.3, 30), np.linspace(-0.6, 0.6, 60))
    q = np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, 3.0)]
    h, w = 240, 320
    depth = np.full((h, w), 3.0 / s_true)
    mask = np.zeros((h, w), bool)
    mask[:, :] = True
    mask[120:] = False
    depth[120:] = 1.5 / s_true  # the occluder
    s_t, n = depth_ratio_scale([q], np.zeros((1, 3)), [depth], [mask], K)
    assert n[0] > 100
    assert s_t[0] == pytest.approx(s_true, rel=1e-9)


def _pen_problem(depth_m: float) -> Problem:
    """One frame, one body point ``depth_m`` below the plane z = 0 (world = camera frame)."""
    t = lambda x, dt=torch.float64: torch.as_tensor(np.asarray(x), dtype=dt)  # noqa: E731
    pb = Problem(
        intrinsics=t(K),
        cam_rot=t(np.eye(3)[None]),
        cam_pos=t(np.zeros((1, 3))),
        times=t([0.0]),
        kp_cam=t(np.zeros((1, 1, 3))),
        kp_2d=t(np.zeros((1, 1, 2))),
        kp_conf=t(np.zeros((1, 1))),
        smooth_cam=t(np.zeros((1, 1, 3))),
    )
    pb.pen_frame = t([0], torch.long)
    pb.pen_body = t([[0.0, 0.0, -depth_m]])
    pb.sdf = lambda p: (p[:, 2].copy(), np.tile([0.0, 0.0, 1.0], (len(p), 1)))
    return pb


@pytest.mark.parametrize("sat", [None, 0.05])
def test_saturating_pen_loss_stops_pushing_deep_points(sat):
    cfg = ReconstructCfg(pen_saturation=sat)

    def grad_z(depth):
        tau = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
        loss_pen(tau, torch.tensor(1.0, dtype=torch.float64), _pen_problem(depth), cfg).backward()
        return float(tau.grad[0, 2])

    shallow, deep = grad_z(0.03), grad_z(0.20)
    assert shallow < 0 and deep < 0  # both push the body up (out of the plane)
    if sat is None:
        assert abs(deep) >= abs(shallow)  # Huber: a constant push beyond its threshold
    else:
        assert abs(deep) < 0.2 * abs(shallow)  # redescending: a 20 cm penetration is an outlier


def test_robust_settings_are_validated():
    with pytest.raises(InvalidConfig, match="init_pose is 'pnp'; valid choices: depth_ratio"):
        ReconstructCfg(init_pose="pnp")
    with pytest.raises(InvalidConfig, match="pen_saturation must be > 0"):
        ReconstructCfg(pen_saturation=0.0)
    for bad in (float("nan"), -0.01, float("inf")):
        with pytest.raises(InvalidConfig, match="pen_slack must be a finite depth >= 0"):
            ReconstructCfg(pen_slack=bad)
    with pytest.raises(InvalidConfig, match="contact_pass_iters must be >= 0"):
        ReconstructCfg(contact_pass_iters=-1)
    with pytest.raises(InvalidConfig, match="contact_conflict must be > 0 or None"):
        ReconstructCfg(contact_conflict=float("nan"))


def test_visible_points_drop_self_occluded_and_scene_occluded_points():
    from meshmimic_envs.reconstruct.align import visible_points

    # two fronto-parallel plates of body points on a 1 cm grid: the near one 3 m away, the far one
    # 30 cm behind it over the same pixels (a limb behind another), plus a lone plate to the side
    g = np.stack(np.meshgrid(np.arange(-0.1, 0.1, 0.01), np.arange(-0.1, 0.1, 0.01)), -1)
    g = g.reshape(-1, 2)
    near = np.c_[g, np.full(len(g), 3.0)]
    far = np.c_[g * 3.3 / 3.0, np.full(len(g), 3.3)]  # projects onto the near plate's pixels
    side = np.c_[g + [0.5, 0.0], np.full(len(g), 3.0)]
    pts = np.concatenate([near, far, side])
    cand = np.ones(len(pts), bool)
    vis = visible_points(pts, cand, K, (240, 320))
    n = len(g)
    assert vis[:n].all() and not vis[n : 2 * n].any() and vis[2 * n :].all()
    # a depth map (units of 1/0.5 m) where a box 2 m away covers the side plate's pixels and the
    # person mask covers the near plate's
    depth = np.zeros((240, 320), np.float32)
    mask = np.zeros((240, 320), bool)
    uv = (pts @ K.T)[:, :2] / (pts @ K.T)[:, 2:]
    u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    depth[v[:n], u[:n]], mask[v[:n], u[:n]] = 3.0 / 0.5, True
    depth[v[2 * n :], u[2 * n :]] = 2.0 / 0.5
    vis = visible_points(pts, cand, K, (240, 320), depth=depth, mask=mask, scale=0.5)
    assert vis[:n].all() and not vis[n:].any()


def test_initial_pose_interpolates_frames_without_enough_keypoints():
    from types import SimpleNamespace

    from meshmimic_envs.reconstruct.initial import initial_pose

    joints, shift, kp, _ = _bodies(v=12)
    conf = np.ones(kp.shape[:2])
    conf[4:8, 3:] = 0.0  # an occluder leaves 3 keypoints in frames 4-7
    kp = kp.copy()
    kp[4:8, :3] += 25.0  # and those few are misleading
    v = len(joints)
    pb = SimpleNamespace(
        kp_cam=torch.as_tensor(joints),
        kp_2d=torch.as_tensor(kp),
        kp_conf=torch.as_tensor(conf),
        cam_rot=torch.as_tensor(np.tile(np.eye(3), (v, 1, 1))),
        cam_pos=torch.zeros(v, 3, dtype=torch.float64),
        times=torch.as_tensor(np.arange(v) / 30.0),
    )
    bundle = SimpleNamespace(
        intrinsics=K,
        depth=np.zeros((v, 240, 320), np.float32),  # no depth: the scale falls back
        mask=np.zeros((v, 240, 320), bool),
    )
    surf = joints.copy()
    facing = np.ones(surf.shape[:2], bool)
    tau, s, info = initial_pose(bundle, np.arange(v), pb, surf, facing, 0.7, 0.08)
    assert s == 0.7 and info["interpolated_frames"] == 4
    np.testing.assert_allclose(tau[[0, 3, 8, 11]], shift[[0, 3, 8, 11]], atol=1e-6)
    # the static camera: the body centre moves linearly from frame 3 to frame 8
    for i in range(4, 8):
        w = (i - 3) / 5
        np.testing.assert_allclose(tau[i], (1 - w) * shift[3] + w * shift[8], atol=1e-6)
