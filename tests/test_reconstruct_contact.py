"""Issue 20, second pass: the scene Chamfer measured to the other surface (not to its samples), the
unbiased top edge of a wall, the conflict rule of L_pen, and the contact-consistent pass on a real
capture (the body does not pass through the terrain it comes with)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from meshmimic_envs.reconstruct import ReconstructCfg
from meshmimic_envs.reconstruct.losses import Problem
from meshmimic_envs.reconstruct.metrics import scene_chamfer, w_mpjpe
from meshmimic_envs.reconstruct.problem import set_pen
from meshmimic_envs.reconstruct.scene import complete_terrain
from meshmimic_envs.terrain import Box, Terrain, fit_terrain

REGION = np.array([[-2.0, -2.0, -0.5], [2.0, 2.0, 2.0]])
BOX = Box(center=(0.0, 0.0, 0.4), half_extents=(0.5, 0.3, 0.4))


def test_scene_chamfer_to_the_surface_has_no_sampling_floor():
    truth = Terrain(name="truth", boxes=(BOX,), ground=True)
    # the same scene plus a small box far outside the region: other areas, so other samples
    far = Box(center=(9.0, 9.0, 0.05), half_extents=(0.05, 0.05, 0.05))
    same = Terrain(name="same", boxes=(BOX, far), ground=True)
    assert scene_chamfer(same, truth, REGION) < 1e-6
    # the estimator before: the nearest of the other's 30,000 samples; two samplings of one
    # surface are about 1/(2 sqrt(density)) apart (~2 cm here), whatever the scene
    assert scene_chamfer(same, truth, REGION, to="points") > 0.01
    # a top 4 cm too high: the top's samples are 4 cm from the truth (the raised walls' strips
    # less), the ground's 0; the surface estimator grows with the offset
    offsets = [0.02, 0.04, 0.08]
    vals = []
    for dz in offsets:
        hi = Box(center=(0.0, 0.0, 0.4 + dz / 2), half_extents=(0.5, 0.3, 0.4 + dz / 2))
        vals.append(scene_chamfer(Terrain(name="hi", boxes=(hi,), ground=True), truth, REGION))
    assert 0 < vals[0] < vals[1] < vals[2] < 0.08
    # each half is about the top's share of the exposed area times dz (the 0.6 m^2 top of about
    # 18.6 m^2 in the region: 15.4 of ground, 0.6 of top, 2.6 of walls): 2.6 mm at 8 cm
    assert vals[2] == pytest.approx(0.08 * 0.6 / 18.6, rel=0.3)


def test_a_wall_made_box_reaches_the_wall_top_edge():
    # a 1.14 m front wall (y = -0.5, x in [-1, 0.5]) whose top is never seen; points uniform in
    # height: their 98 % quantile (the estimator before) lies 2.3 cm below the edge
    rng = np.random.default_rng(0)
    n = 4000
    wall = np.c_[rng.uniform(-1.0, 0.5, n), np.full(n, -0.5), rng.uniform(0.0, 1.14, n)]
    normals = np.tile([0.0, 1.0, 0.0], (n, 1))
    fitted = fit_terrain(wall, normals)
    view = np.array([-0.25, 3.0, 1.6])
    (box,) = complete_terrain(fitted, wall, normals, viewpoint=view, walls=True).boxes
    assert box.center[2] + box.half_extents[2] == pytest.approx(1.14, abs=0.005)
    # with the pixel row the depth-edge filter drops at the edge (1 px of a 277 px focal length
    # at the wall's distance, 3.5 m): the top rises by that row, 1.3 cm
    (raised,) = complete_terrain(
        fitted, wall, normals, viewpoint=view, walls=True, pixel_angle=1 / 277, lost_px=1.0
    ).boxes
    rise = raised.center[2] + raised.half_extents[2] - (box.center[2] + box.half_extents[2])
    assert rise == pytest.approx(np.hypot(3.5, 1.6 - 1.14) / 277, rel=0.05)


class _Bundle:
    """The fields of a capture bundle that ``set_pen`` reads: one frame, identity camera."""

    def __init__(self, surface_cam):
        self.surface_cam = surface_cam[None]
        self.cam_to_world = np.eye(4)[None]


def test_conflicting_deep_points_stay_out_of_the_penetration_term():
    t = lambda x, d=torch.float64: torch.as_tensor(np.asarray(x), dtype=d)  # noqa: E731
    pb = Problem(
        intrinsics=t(np.eye(3)),
        cam_rot=t(np.eye(3)[None]),
        cam_pos=t(np.zeros((1, 3))),
        times=t([0.0]),
        kp_cam=t(np.zeros((1, 1, 3))),
        kp_2d=t(np.zeros((1, 1, 2))),
        kp_conf=t(np.zeros((1, 1))),
        smooth_cam=t(np.zeros((1, 1, 3))),
    )
    pb.sdf = lambda p: (p[:, 2].copy(), np.tile([0.0, 0.0, 1.0], (len(p), 1)))  # ground z = 0
    # points 1 cm, 5 cm and 20 cm under the ground, one 30 cm above (not near)
    q = np.array([[0.0, 0.0, -0.01], [0.0, 0.0, -0.05], [0.0, 0.0, -0.2], [0.0, 0.0, 0.3]])
    cfg = ReconstructCfg()
    args = (pb, _Bundle(q), np.array([0]), np.zeros((1, 3)), 1.0, cfg)
    assert set_pen(*args) == 3
    assert set_pen(*args, deepest=0.03) == 1
    np.testing.assert_allclose(pb.pen_body.numpy(), q[:1])
    # points named in ``always`` (the feet) stay in whatever their depth
    assert set_pen(*args, deepest=0.03, always=np.array([2])) == 2


@pytest.mark.slow
def test_contact_pass_keeps_the_body_out_of_its_own_terrain():
    """A real capture (climb/2, mocap frames 800:1160, person scale 0.85, high noise: the sweep's
    t16): without the pass the feet stand centimetres inside the box the wall step
    made (not in the refinement's SDF); with it, they stand on it."""
    from meshmimic_envs.capture.synthetic import climb_capture
    from meshmimic_envs.human.surface import body_surface_points
    from meshmimic_envs.reconstruct import reconstruct

    bundle, motion, terrain, truth = climb_capture(
        2,
        frames=(800, 1160),
        noise="high",
        seed=16,
        person_scale=0.85,
    )

    def own_penetration(cfg):
        out, ter, _ = reconstruct(bundle, cfg)
        pts, _, _ = body_surface_points(out, points_per_bone=16)
        phi = ter.sdf(pts.reshape(-1, 3))[0].reshape(pts.shape[:2])
        return float((phi.min(axis=1) < -0.01).mean()), w_mpjpe(out.positions, motion.positions)

    without, w0 = own_penetration(ReconstructCfg(contact_pass_iters=0))
    with_pass, w1 = own_penetration(ReconstructCfg())
    print(f"own penetration > 1 cm {without:.2f} -> {with_pass:.2f}, W-MPJPE {w0:.4f} -> {w1:.4f}")
    assert without > 0.1
    assert with_pass < 0.5 * without and with_pass < 0.05
    assert w1 < w0 + 0.01  # the motion does not pay for it
