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


def _wall_points(x, y, z, n=1500, axis=0, seed=0):
    """Points on a vertical plane at ``y`` (axis 0: spanning x) or at ``x`` (axis 1: spanning
    y), with their normals."""
    rng = np.random.default_rng(seed)
    a, h = rng.uniform(*x, n), rng.uniform(*z, n)
    if axis == 0:
        return np.c_[a, np.full(n, y), h], np.tile([0.0, 1.0, 0.0], (n, 1))
    return np.c_[np.full(n, y), a, h], np.tile([1.0, 0.0, 0.0], (n, 1))


def _fit(points, normals):
    from meshmimic_envs.terrain import fit_terrain

    return fit_terrain(points, normals)


def test_a_box_seen_only_by_its_walls_is_made_behind_them():
    # a 1.1 m box x in [-1, 0.5], y in [-1.1, -0.5] whose top the camera (at (-3, 3), 1.6 m high)
    # never sees: its front wall (y = -0.5), its side wall (x = -1, y in [-1.1, -0.5]) and the
    # floor in front
    front, fn = _wall_points((-1.0, 0.5), -0.5, (0.0, 1.1))
    side, sn = _wall_points((-1.1, -0.5), -1.0, (0.0, 1.1), axis=1, seed=1)
    floor, flo = _top_points((-2.0, 2.0), (-0.45, 2.0), 0.0, n=6000, seed=2)
    pts, nrm = np.concatenate([front, side, floor]), np.concatenate([fn, sn, flo])
    fitted = _fit(pts, nrm)
    assert not fitted.boxes  # the fit alone makes no box of walls
    view = np.array([-3.0, 3.0, 1.6])
    out = complete_terrain(fitted, pts, nrm, viewpoint=view, walls=True)
    (box,) = out.boxes
    lo = np.asarray(box.corners()).min(0)
    hi = np.asarray(box.corners()).max(0)
    np.testing.assert_allclose(lo, [-1.0, -1.1, 0.0], atol=0.05)
    np.testing.assert_allclose(hi, [0.5, -0.5, 1.1], atol=0.05)
    assert out.metadata["completed"]["wall_boxes"] == 1
    # without the side wall the depth is wall_depth, and a seen floor behind it cuts it short
    pts2 = np.concatenate([front, floor])
    nrm2 = np.concatenate([fn, flo])
    (deep,) = complete_terrain(_fit(pts2, nrm2), pts2, nrm2, viewpoint=view, walls=True).boxes
    assert np.asarray(deep.corners())[:, 1].min() == pytest.approx(-0.9, abs=0.05)  # 0.4 m
    behind, bn = _top_points((-1.0, 0.5), (-2.0, -0.75), 0.0, n=800, seed=3)
    pts3, nrm3 = np.concatenate([pts2, behind]), np.concatenate([nrm2, bn])
    (cut,) = complete_terrain(_fit(pts3, nrm3), pts3, nrm3, viewpoint=view, walls=True).boxes
    assert np.asarray(cut.corners())[:, 1].min() == pytest.approx(-0.75, abs=0.05)


def test_a_box_cut_in_two_extends_along_its_wall_and_feet_extend_a_top():
    # the fit gave two pieces of one 0.95 m box (x in [-1, -0.3] and [0.1, 0.5]); its front wall
    # spans x in [-1, 0.5]
    pieces = Terrain(
        name="fit",
        boxes=(
            Box(center=(-0.65, -0.75, 0.475), half_extents=(0.35, 0.25, 0.475)),
            Box(center=(0.3, -0.75, 0.475), half_extents=(0.2, 0.25, 0.475)),
        ),
    )
    wall, wn = _wall_points((-1.0, 0.5), -0.5, (0.0, 0.95))
    poly = _fit(wall, wn).planes
    fitted = Terrain(name="fit", boxes=pieces.boxes, planes=poly)
    view = np.array([0.0, 3.0, 1.6])
    out = complete_terrain(fitted, wall, wn, viewpoint=view, walls=True)
    (box,) = out.boxes  # both pieces extend to the whole wall: one box
    xs = np.asarray(box.corners())[:, 0]
    # the upper edge's 1 % and 99 % quantiles: within a few centimetres of its ends
    assert xs.min() == pytest.approx(-1.0, abs=0.05) and xs.max() == pytest.approx(0.5, abs=0.05)
    # feet at rest at the top's height, up to 25 cm behind the box's back (y = -1.0): the top
    # reaches them and half a foot beyond
    feet = np.c_[np.full(10, -0.2), np.linspace(-1.25, -1.2, 10), np.full(10, 0.95)]
    ext = complete_terrain(out, np.zeros((0, 3)), np.zeros((0, 3)), support=feet)
    (top,) = ext.boxes
    assert np.asarray(top.corners())[:, 1].min() == pytest.approx(-1.25 - 0.1, abs=1e-6)
    assert ext.metadata["completed"]["support_extended"] == 1
    # feet at rest far from every top make no box of their own
    many = np.c_[np.full(12, 2.0), np.linspace(2.0, 2.1, 12), np.full(12, 0.5)]
    assert len(complete_terrain(out, np.zeros((0, 3)), np.zeros((0, 3)), support=many).boxes) == 1
