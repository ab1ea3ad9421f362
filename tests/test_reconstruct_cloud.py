"""The terrain fit of the reconstruction on a real rendered capture's background cloud: the
vectorised three-point normals of the plane extraction equal the per-seed loop bit for bit (the
canonical scene CB1 is fitted through them and rebuilds exactly); the penetration shares of the
sweep on known answers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from meshmimic_envs.capture.synthetic import CameraCfg, climb_capture
from meshmimic_envs.reconstruct import ReconstructCfg
from meshmimic_envs.reconstruct.backproject import background_cloud
from meshmimic_envs.terrain import planes

CAM = CameraCfg(width=160, height=120)


@pytest.fixture(scope="module")
def high():
    """climb/1, 1 s at 30 fps, high noise (2 % per-pixel depth noise): the bundle and its truth."""
    return climb_capture(1, frames=(1600, 1720), fps=30, noise="high", seed=3, cam=CAM)


def _cloud(bundle):
    cfg = ReconstructCfg()
    frames = np.flatnonzero(bundle.frame_valid)[::2]
    return background_cloud(
        bundle,
        frames=frames,
        edge_rel=cfg.depth_edge_rel,
        stride=cfg.cloud_stride,
        voxel_units=1e-6,  # no voxel merging: every pixel's own point
        mask_dilation_px=cfg.mask_dilation_px,
    )


def test_three_point_normals_equal_the_per_seed_loop_bit_for_bit(high):
    bundle, _, _, truth = high
    points, normals = _cloud(bundle)
    points = points * truth["scale"]
    rng = np.random.default_rng(7)
    pool = rng.choice(len(points), 3000, replace=False)
    seeds = rng.choice(pool, 200, replace=False)
    cos_tol = math.cos(math.radians(25.0))
    r_new, r_old = np.random.default_rng(11), np.random.default_rng(11)
    new = planes._three_point_normals(points, normals, seeds, pool, r_new, cos_tol)
    old = planes._three_point_normals_loop(points, normals, seeds, pool, r_old, cos_tol)
    assert np.array_equal(new, old)
    assert r_new.bit_generator.state == r_old.bit_generator.state  # the same draws, in order
    assert (np.abs(new - normals[seeds]).sum(axis=1) > 1e-9).mean() > 0.5  # most were replaced


def test_penetration_shares_known_answers():
    """Truth 3 cm inside the ground in frames 10-19, the prediction 2 cm deeper than the truth in
    frames 5-14: truth share 50 %; excess (over 1 cm deeper than the truth) frames 5-14, 50 %;
    where the truth is clear (frames 0-9) the prediction is deeper than 1 cm in 5-9, 50 %."""
    from meshmimic_envs.capture.synthetic import load_climb
    from meshmimic_envs.human.surface import body_surface_points
    from meshmimic_envs.reconstruct.metrics import penetration_excess
    from meshmimic_envs.terrain import Terrain

    m = load_climb(0).slice(400, 420)
    pts, _, _ = body_surface_points(m, points_per_bone=16)
    on_ground = m.positions - np.array([0.0, 0.0, 1.0]) * pts[..., 2].min(axis=1)[:, None, None]

    def lowered(pos, frames, dz):
        out = pos.copy()
        out[frames, :, 2] -= dz
        return dataclasses.replace(m, positions=out)

    truth = lowered(on_ground, slice(10, 20), 0.03)
    pred = lowered(truth.positions, slice(5, 15), 0.02)
    ground = Terrain(name="ground", ground=True)
    out = penetration_excess(pred, ground, truth)
    assert out["truth_penetration_frames_1cm"] == pytest.approx(0.5)
    assert out["penetration_excess_frames_1cm"] == pytest.approx(0.5)
    assert out["penetration_clear_frames_1cm"] == pytest.approx(0.5)
    # the truth itself: no excess, clear frames clear
    same = penetration_excess(truth, ground, truth)
    assert same["penetration_excess_frames_1cm"] == 0.0
    assert same["penetration_clear_frames_1cm"] == 0.0
