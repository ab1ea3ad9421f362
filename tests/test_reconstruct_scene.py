"""Completion of the fitted terrain of a monocular capture: ground z = 0, floor slabs dropped, boxes
extruded to the ground, duplicate layers merged, far sides out to their top points; the torch TSDF
lookup and the TSDF built near the solids only."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import torch

from meshmimic_envs.reconstruct.losses import GridSdf
from meshmimic_envs.reconstruct.scene import complete_terrain
from meshmimic_envs.terrain import TSDF, Box, Terrain

rec = importlib.import_module("meshmimic_envs.reconstruct.reconstruct")


def _top_points(x, y, z, n=2000, seed=0):
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(*x, n), rng.uniform(*y, n), np.full(n, z)]
    return pts, np.tile([0.0, 0.0, 1.0], (n, 1))


def test_floor_slab_dropped_boxes_extruded_and_duplicates_merged():
    fitted = Terrain(
        name="fit",
        ground=False,
        boxes=(
            Box(center=(0.0, 0.0, -0.015), half_extents=(2.5, 2.0, 0.027)),  # floor slab, top 1 cm
            Box(center=(0.0, 0.0, 0.22), half_extents=(0.5, 0.5, 0.26)),  # top 0.48, bottom -0.04
            Box(center=(0.01, 0.0, 0.19), half_extents=(0.48, 0.5, 0.23)),  # the same top, 0.42
        ),
    )
    out = complete_terrain(fitted, np.zeros((0, 3)), np.zeros((0, 3)))
    assert out.ground
    assert len(out.boxes) == 1
    (box,) = out.boxes
    # standing on the ground: centre z = half height = top / 2 = 0.48 / 2
    assert box.center[2] == pytest.approx(0.24) and box.half_extents[2] == pytest.approx(0.24)
    assert out.metadata["completed"]["boxes_fitted"] == 3


def test_far_side_reaches_the_top_points_and_the_lost_pixel_row():
    # a 95 cm box fitted 0.26 m deep (y in [-0.65, -0.39]); its top points reach y = -0.78; the
    # camera looks from +y, so only the -y side may move
    fitted = Terrain(
        name="fit", boxes=(Box(center=(0.0, -0.52, 0.475), half_extents=(0.8, 0.13, 0.475)),)
    )
    pts, nrm = _top_points((-0.8, 0.8), (-0.78, -0.3), 0.95)
    view = np.array([0.0, 3.5, 1.6])
    plain = complete_terrain(fitted, pts, nrm, viewpoint=view)
    (b,) = plain.boxes
    y_lo, y_hi = b.center[1] - b.half_extents[1], b.center[1] + b.half_extents[1]
    assert y_hi == pytest.approx(-0.39)  # the side facing the camera keeps its wall
    assert y_lo == pytest.approx(np.quantile(pts[:, 1], 0.02), abs=1e-9)
    lost = complete_terrain(fitted, pts, nrm, viewpoint=view, pixel_angle=1 / 200, lost_px=1.0)
    (c,) = lost.boxes
    # one pixel row at the far edge: (distance / focal) / sin(elevation) = d^2 / (f dz)
    dv = view[:2] - np.array(fitted.boxes[0].center[:2])
    d2 = dv @ dv + (view[2] - 0.95) ** 2
    row = d2 / (200 * (view[2] - 0.95))
    assert c.center[1] - c.half_extents[1] == pytest.approx(y_lo - row, rel=1e-6)


def test_grid_sdf_equals_tsdf_query_with_gradient():
    terrain = Terrain.from_boxes([Box(center=(0.1, 0, 0.5), half_extents=(0.6, 0.4, 0.5), yaw=0.3)])
    bounds = np.array([[-1.0, -1.0, -0.2], [1.2, 1.0, 1.3]])
    tsdf = TSDF.from_mesh(terrain, voxel_size=0.05, truncation=0.12, bounds=bounds)
    pts = np.random.default_rng(0).uniform([-1.3, -1.1, -0.3], [1.4, 1.1, 1.5], (2000, 3))
    dist, grad = tsdf.query(pts)
    p = torch.tensor(pts, requires_grad=True)
    out = GridSdf(tsdf)(p)
    out.sum().backward()
    np.testing.assert_allclose(out.detach().numpy(), dist, atol=1e-12)
    np.testing.assert_allclose(p.grad.numpy(), grad, atol=1e-10)  # zero outside the grid too


def test_tsdf_near_solids_only_equals_the_full_tsdf():
    terrain = Terrain.from_boxes(
        [
            Box(center=(0.1, 0, 0.5), half_extents=(0.6, 0.4, 0.5), yaw=0.3),
            Box(center=(1.1, 0.2, 0.2), half_extents=(0.3, 0.4, 0.2)),
        ]
    )
    bounds = np.array([[-1.0, -1.0, -0.2], [2.2, 1.0, 1.3]])
    full = TSDF.from_mesh(terrain, voxel_size=0.05, truncation=0.12, bounds=bounds)
    near = rec.terrain_tsdf(terrain, bounds, 0.05, 0.12)
    assert near.shape == full.shape
    np.testing.assert_array_equal(near.values, full.values)
    np.testing.assert_array_equal(near.origin, full.origin)
