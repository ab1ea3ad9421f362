"""Terrain surface heights under xy points: the critic's privileged scene observation.

``h(x, y) = max(0 [ground], max over solids of the top of the solid above (x, y))``, computed
analytically:

- Box: the top ``c_z + h_z`` where ``|R^T (x - c)|_xy <= (h_x, h_y)``.
- Convex mesh: a vertical line meets a convex polytope in ``[max_lower, min_upper]``, where upper
  (lower) faces are those with ``n_z > 0`` (``< 0``) and each face plane ``n . x = d`` gives ``z =
  (d - n_xy . xy) / n_z``; vertical faces must hold ``n_xy . xy <= d``. The top is ``min_upper``
  when the interval is not empty.
- Other meshes: the highest hit of a downward ray (trimesh's ray-triangle intersector).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from meshmimic_envs.errors import InvalidTerrain

if TYPE_CHECKING:
    from meshmimic_envs.terrain.terrain import Terrain

_VERTICAL = 1e-9


def _points_xy(points_xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(points_xy, dtype=np.float64)
    if xy.ndim == 1 and xy.shape[0] in (2, 3):
        xy = xy[None]
    if xy.ndim != 2 or xy.shape[1] not in (2, 3):
        raise InvalidTerrain(f"sample_heights: points_xy must have shape (N, 2), got {xy.shape}")
    return xy[:, :2]


def convex_top(xy: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Top z (N,) of a convex polytope ``{x : normals @ x <= offsets}`` above ``xy`` (N, 2); -inf
    off it."""
    nz = normals[:, 2]
    rhs = offsets[None, :] - xy @ normals[:, :2].T  # (N, P): n_z z <= rhs
    up, down, vert = nz > _VERTICAL, nz < -_VERTICAL, np.abs(nz) <= _VERTICAL
    top = (rhs[:, up] / nz[up]).min(axis=1) if up.any() else np.full(len(xy), np.inf)
    bottom = (rhs[:, down] / nz[down]).max(axis=1) if down.any() else np.full(len(xy), -np.inf)
    ok = bottom <= top + 1e-12
    if vert.any():
        ok &= (rhs[:, vert] >= -1e-12).all(axis=1)
    return np.where(ok, top, -np.inf)


def mesh_top(xy: np.ndarray, mesh) -> np.ndarray:
    """Highest intersection z (N,) of a downward vertical ray with a triangle mesh; -inf where
    none."""
    zmax = float(mesh.bounds[1, 2]) + 1.0
    origins = np.c_[xy, np.full(len(xy), zmax)]
    dirs = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
    locs, idx, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    top = np.full(len(xy), -np.inf)
    if len(idx):
        np.maximum.at(top, idx, locs[:, 2])
    return top


def sample_heights(terrain: Terrain, points_xy: np.ndarray) -> np.ndarray:
    """Terrain surface height (N,) in m under each of ``points_xy`` (N, 2) (world frame, m).

    The maximum over the solids' tops and the ground (0 m, when ``terrain.ground``); where nothing
    lies under a point and there is no ground, ``-inf``.
    """
    xy = _points_xy(points_xy)
    n = len(xy)
    height = np.zeros(n) if terrain.ground else np.full(n, -np.inf)
    for box in terrain.boxes:
        c, s = np.cos(box.yaw), np.sin(box.yaw)
        dx, dy = xy[:, 0] - box.center[0], xy[:, 1] - box.center[1]
        inside = (np.abs(c * dx + s * dy) <= box.half_extents[0]) & (
            np.abs(c * dy - s * dx) <= box.half_extents[1]
        )
        height = np.where(inside, np.maximum(height, box.top_height), height)
    for mesh, solid in zip(terrain.meshes, terrain._mesh_solids, strict=True):
        if solid.convex:
            top = convex_top(xy, solid.plane_normals, solid.plane_offsets)
        else:
            top = mesh_top(xy, mesh)
        height = np.maximum(height, top)
    return height


def height_grid(
    center_xy: tuple[float, float],
    size: tuple[float, float],
    shape: tuple[int, int] = (11, 11),
    yaw: float = 0.0,
) -> np.ndarray:
    """xy sample points (H*W, 2) of a ``shape`` grid of ``size`` (m) centred on ``center_xy``,
    rotated by yaw."""
    gx = np.linspace(-size[0] / 2, size[0] / 2, shape[0])
    gy = np.linspace(-size[1] / 2, size[1] / 2, shape[1])
    local = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    c, s = np.cos(yaw), np.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center_xy, float)
