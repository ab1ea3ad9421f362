"""The terrain fit of the reconstruction on a real rendered capture's background cloud: the
vectorised three-point normals of the plane extraction equal the per-seed loop bit for bit (the
canonical scene CB1 is fitted through them and rebuilds exactly)."""

from __future__ import annotations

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
