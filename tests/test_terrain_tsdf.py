"""TSDF grids: against the analytic box SDF (<= half a voxel), gradients, round trip, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from meshmimic_envs.errors import InvalidTerrain
from meshmimic_envs.terrain import TSDF, Box, Terrain, ramp

VOXEL, TRUNC = 0.04, 0.2
BOX = Box(center=(0.1, 0.0, 0.4), half_extents=(0.5, 0.3, 0.4), yaw=0.4)


def _analytic(points: np.ndarray, terrain: Terrain) -> np.ndarray:
    return np.clip(terrain.sdf(points)[0], -TRUNC, TRUNC)


def _queries(grid: TSDF, n: int = 20000, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(grid.bounds[0], grid.bounds[1], (n, 3))


def test_tsdf_from_mesh_within_half_a_voxel():
    truth = Terrain.from_boxes([BOX], ground=False)
    grid = TSDF.from_mesh(BOX.to_mesh(), VOXEL, TRUNC)
    p = _queries(grid)
    d, _ = grid.query(p)
    assert np.abs(d - _analytic(p, truth)).max() <= VOXEL / 2
    # node values are exact: a query at a node returns it
    node = grid.origin + VOXEL * np.array([[10, 9, 8]])
    np.testing.assert_allclose(grid.query(node)[0], _analytic(node, truth), atol=1e-12)


def test_tsdf_of_a_terrain_and_a_ramp_mesh():
    wedge = ramp(start_xy=(0, 0), length=1.5, width=0.8, height=0.4, yaw=0.2)
    truth = Terrain(name="r", meshes=(wedge,), boxes=(BOX,))
    grid = TSDF.from_mesh(
        truth, 0.05, TRUNC, bounds=np.array([[-0.6, -0.6, -0.2], [1.8, 1.0, 0.9]])
    )
    p = _queries(grid, seed=1)
    assert np.abs(grid.query(p)[0] - _analytic(p, truth)).max() <= 0.05 / 2


def test_tsdf_gradient_is_the_interpolant_derivative():
    grid = TSDF.from_mesh(BOX.to_mesh(), VOXEL, TRUNC)
    p = _queries(grid, 500, seed=2)
    _, g = grid.query(p)
    h = 1e-6
    fd = np.stack(
        [(grid.query(p + h * e)[0] - grid.query(p - h * e)[0]) / (2 * h) for e in np.eye(3)], axis=1
    )
    # away from cell faces (where the derivative jumps) they agree to round-off
    u = (p - grid.origin) / VOXEL
    inner = (np.abs(u - np.round(u)) > 1e-3).all(axis=1)
    np.testing.assert_allclose(g[inner], fd[inner], atol=1e-6)
    # near the surface the gradient is close to the unit normal of the analytic SDF
    truth = Terrain.from_boxes([BOX], ground=False)
    d, g_true = truth.sdf(p)
    near = (np.abs(d) < 0.5 * TRUNC) & inner
    cos = (g[near] * g_true[near]).sum(axis=1) / np.linalg.norm(g[near], axis=1)
    assert np.median(cos) > 0.99


@pytest.mark.parametrize("with_normals", [True, False])
def test_tsdf_from_points_within_half_a_voxel(with_normals):
    truth = Terrain.from_boxes([BOX], ground=False)
    pts, nrm = truth.surface_points(25000, rng=3, return_normals=True)
    grid = TSDF.from_points(pts, nrm if with_normals else None, voxel_size=VOXEL, truncation=TRUNC)
    p = _queries(grid, seed=4)
    ref = _analytic(p, truth)
    band = np.abs(ref) < TRUNC - VOXEL  # inside the truncation band (the clip itself is exact)
    err = np.abs(grid.query(p)[0] - ref)[band]
    assert err.max() <= VOXEL / 2


def test_tsdf_save_load_and_bad_input(tmp_path):
    grid = TSDF.from_mesh(BOX.to_mesh(), VOXEL, TRUNC)
    grid.save(tmp_path / "g.npz")
    back = TSDF.load(tmp_path / "g.npz")
    np.testing.assert_array_equal(back.values, grid.values)
    with pytest.raises(InvalidTerrain, match="truncation must be >= voxel_size"):
        TSDF.from_mesh(BOX.to_mesh(), 0.1, 0.05)
    with pytest.raises(InvalidTerrain, match="voxel_size must be > 0"):
        TSDF.from_mesh(BOX.to_mesh(), 0.0, 0.05)
    with pytest.raises(InvalidTerrain, match="NaN"):
        TSDF.from_points(np.full((20, 3), np.nan))
    with pytest.raises(InvalidTerrain, match="degenerate"):
        TSDF.from_points(np.c_[np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)])
    with pytest.raises(InvalidTerrain, match="N >= 10"):
        TSDF.from_points(np.zeros((0, 3)))
    with pytest.raises(InvalidTerrain, match="more than"):
        TSDF.from_mesh(BOX.to_mesh(), 1e-4, 1e-3)
    with pytest.raises(InvalidTerrain, match="not a TSDF"):
        (tmp_path / "bad.npz").write_bytes(b"nope")
        TSDF.load(tmp_path / "bad.npz")
