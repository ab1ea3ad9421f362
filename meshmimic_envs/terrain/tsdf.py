"""Truncated signed distance grid (TSDF) with trilinear interpolation and its analytic gradient.

Node ``(i, j, k)`` sits at ``origin + voxel_size * (i, j, k)`` and holds the signed distance there
(negative inside, m), clipped to ``[-truncation, truncation]``. Queries interpolate trilinearly
inside the cell around the point; the gradient is the exact derivative of that interpolant
(piecewise bilinear in each component; not normalised). Points outside the grid are clamped onto it.

Sources of node values:

- :meth:`TSDF.from_mesh`: exact distances to a closed mesh (or a :class:`Terrain`'s exact SDF), sign
  from its inside test.
- :meth:`TSDF.from_points`: for each node, its nearest cloud point ``p`` with normal ``n``; the
  distance is the point-to-plane distance ``(x - p) . n`` where the node projects onto the local
  patch (tangential offset below the cloud's spacing) and ``s |x - p|`` elsewhere (edges, corners,
  far nodes), where the sign ``s`` is that of the sum of the point-to-plane distances to the 8
  nearest points. Normals are estimated and oriented when not given (see
  :mod:`meshmimic_envs.terrain.normals`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from meshmimic_envs.errors import InvalidTerrain
from meshmimic_envs.terrain.normals import estimate_normals, orient_normals
from meshmimic_envs.terrain.sdf import MeshSolid, mesh_sdf
from meshmimic_envs.terrain.terrain import Terrain

_MAX_NODES = 64_000_000


def _grid(bounds: np.ndarray, voxel_size: float, truncation: float) -> tuple[np.ndarray, tuple]:
    if not (np.isfinite(voxel_size) and voxel_size > 0):
        raise InvalidTerrain(f"TSDF: voxel_size must be > 0 m, got {voxel_size}")
    if not (np.isfinite(truncation) and truncation >= voxel_size):
        raise InvalidTerrain(
            f"TSDF: truncation must be >= voxel_size ({voxel_size} m), got {truncation}"
        )
    bounds = np.asarray(bounds, dtype=np.float64)
    if bounds.shape != (2, 3) or not np.isfinite(bounds).all() or (bounds[1] < bounds[0]).any():
        raise InvalidTerrain(
            f"TSDF: bounds must be finite [[xmin, ymin, zmin], [xmax, ymax, zmax]], "
            f"got {bounds.tolist()}"
        )
    shape = tuple(int(s) for s in np.ceil((bounds[1] - bounds[0]) / voxel_size).astype(int) + 2)
    if int(np.prod(shape)) > _MAX_NODES:
        raise InvalidTerrain(
            f"TSDF: grid {shape} has more than {_MAX_NODES} nodes; use a larger "
            "voxel_size or smaller bounds"
        )
    return bounds[0].copy(), shape


def _nodes(origin: np.ndarray, shape: tuple, voxel_size: float) -> np.ndarray:
    axes = [origin[d] + voxel_size * np.arange(shape[d]) for d in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _exact_mesh_sdf(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    return mesh_sdf(points, MeshSolid.from_mesh(mesh))[0]


@dataclass(frozen=True, eq=False)
class TSDF:
    """A truncated signed distance grid, m (see the module docstring)."""

    origin: np.ndarray
    """World position (3,) of node (0, 0, 0), m."""
    voxel_size: float
    """Node spacing, m."""
    truncation: float
    """Values are clipped to +-truncation, m."""
    values: np.ndarray
    """Signed distances (nx, ny, nz) at the nodes, m."""

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)

    @property
    def bounds(self) -> np.ndarray:
        """World bounds (2, 3) of the node grid, m."""
        return np.stack([self.origin, self.origin + self.voxel_size * (np.array(self.shape) - 1)])

    @classmethod
    def from_mesh(
        cls, mesh, voxel_size: float, truncation: float, bounds: np.ndarray | None = None
    ) -> TSDF:
        """TSDF of a closed mesh (``trimesh.Trimesh``) or of a ``Terrain`` (its exact SDF, ground
        included).

        ``bounds`` (2, 3) defaults to the mesh bounds padded by ``truncation``.
        """

        if isinstance(mesh, Terrain):
            sdf = lambda q: mesh.sdf(q)[0]  # noqa: E731
            default = mesh.bounds()
        elif isinstance(mesh, trimesh.Trimesh):
            if len(mesh.faces) == 0 or not mesh.is_watertight:
                raise InvalidTerrain(
                    "TSDF.from_mesh: the mesh must be closed (watertight) and not empty"
                )
            sdf = lambda q: _exact_mesh_sdf(mesh, q)  # noqa: E731
            default = np.asarray(mesh.bounds)
        else:
            raise InvalidTerrain(
                f"TSDF.from_mesh: expected a trimesh.Trimesh or Terrain, got {type(mesh)}"
            )
        if bounds is None:
            bounds = default + np.array([[-truncation], [truncation]])
        origin, shape = _grid(bounds, voxel_size, truncation)
        nodes = _nodes(origin, shape, voxel_size)
        values = np.clip(sdf(nodes), -truncation, truncation).reshape(shape)
        return cls(origin, float(voxel_size), float(truncation), values)

    @classmethod
    def from_points(
        cls,
        points: np.ndarray,
        normals: np.ndarray | None = None,
        voxel_size: float = 0.02,
        truncation: float = 0.1,
        bounds: np.ndarray | None = None,
        k_normals: int = 24,
    ) -> TSDF:
        """TSDF of a surface point cloud (N, 3), m, with outward normals (N, 3) or estimated ones.

        Raises:
            InvalidTerrain: fewer than 10 points, non-finite points/normals, a degenerate cloud, or
            normals of the wrong shape.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 10:
            raise InvalidTerrain(
                f"TSDF.from_points: points must have shape (N >= 10, 3), got {p.shape}"
            )
        if not np.isfinite(p).all():
            raise InvalidTerrain("TSDF.from_points: points hold NaN or inf")
        if np.linalg.matrix_rank(p - p.mean(axis=0), tol=1e-9) < 2:
            raise InvalidTerrain(
                "TSDF.from_points: the points are degenerate (coincident or collinear)"
            )
        tree = cKDTree(p)
        if normals is None:
            n = orient_normals(p, estimate_normals(p, k=k_normals, tree=tree), tree=tree)
        else:
            n = np.asarray(normals, dtype=np.float64)
            if n.shape != p.shape or not np.isfinite(n).all():
                raise InvalidTerrain(
                    f"TSDF.from_points: normals must be finite with shape {p.shape}, got {n.shape}"
                )
            n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        spacing = float(np.median(tree.query(p, k=2)[0][:, 1]))
        if bounds is None:
            bounds = np.stack([p.min(axis=0) - truncation, p.max(axis=0) + truncation])
        origin, shape = _grid(bounds, voxel_size, truncation)
        nodes = _nodes(origin, shape, voxel_size)
        k = min(8, len(p))
        dists, idxs = tree.query(nodes, k=k)
        dist, idx = dists[:, 0], idxs[:, 0]
        along = ((nodes - p[idx]) * n[idx]).sum(axis=1)
        # The sign votes over the k nearest patches: the nearest point alone may sit on an edge of
        # the face the node is not in front of.
        vote = ((nodes[:, None, :] - p[idxs]) * n[idxs]).sum(axis=2).sum(axis=1)
        tangential = np.sqrt(np.maximum(dist**2 - along**2, 0.0))
        value = np.where(
            (tangential <= spacing) & (np.sign(along) == np.sign(vote)),
            along,
            np.where(vote >= 0, dist, -dist),
        )
        values = np.clip(value, -truncation, truncation).reshape(shape)
        return cls(origin, float(voxel_size), float(truncation), values)

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trilinear signed distance (N,) and its gradient (N, 3) at points (N, 3), m."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InvalidTerrain(f"TSDF.query: points must have shape (N, 3), got {p.shape}")
        shape = np.array(self.shape)
        u = (p - self.origin) / self.voxel_size
        inside = (u >= 0) & (u <= shape - 1)
        u = np.clip(u, 0, shape - 1)
        i0 = np.minimum(np.floor(u).astype(np.int64), shape - 2)
        f = u - i0
        v = self.values
        x0, y0, z0 = i0[:, 0], i0[:, 1], i0[:, 2]
        c = np.empty((len(p), 2, 2, 2))
        for a in (0, 1):
            for b in (0, 1):
                for d in (0, 1):
                    c[:, a, b, d] = v[x0 + a, y0 + b, z0 + d]
        fx, fy, fz = f[:, 0:1], f[:, 1:2], f[:, 2:3]
        # interpolate along z, then y, then x, keeping the partial derivatives
        cz = c[:, :, :, 0] * (1 - fz[:, :, None]) + c[:, :, :, 1] * fz[:, :, None]  # (N, 2, 2)
        dcz = c[:, :, :, 1] - c[:, :, :, 0]
        cy = cz[:, :, 0] * (1 - fy) + cz[:, :, 1] * fy  # (N, 2)
        dcy_dz = dcz[:, :, 0] * (1 - fy) + dcz[:, :, 1] * fy
        dcy_dy = cz[:, :, 1] - cz[:, :, 0]
        val = cy[:, 0] * (1 - fx[:, 0]) + cy[:, 1] * fx[:, 0]
        grad = (
            np.stack(
                [
                    cy[:, 1] - cy[:, 0],
                    dcy_dy[:, 0] * (1 - fx[:, 0]) + dcy_dy[:, 1] * fx[:, 0],
                    dcy_dz[:, 0] * (1 - fx[:, 0]) + dcy_dz[:, 1] * fx[:, 0],
                ],
                axis=1,
            )
            / self.voxel_size
        )
        grad[~inside] = 0.0  # clamped components do not change with the point
        return val, grad

    def save(self, path: str | Path) -> None:
        """Write an ``.npz`` (origin, voxel_size, truncation, values)."""
        np.savez_compressed(
            path,
            origin=self.origin,
            voxel_size=self.voxel_size,
            truncation=self.truncation,
            values=self.values,
        )

    @classmethod
    def load(cls, path: str | Path) -> TSDF:
        try:
            with np.load(path) as d:
                return cls(d["origin"], float(d["voxel_size"]), float(d["truncation"]), d["values"])
        except (OSError, KeyError, ValueError) as exc:
            raise InvalidTerrain(
                f"{path}: not a TSDF .npz (origin, voxel_size, truncation, values): {exc}"
            ) from exc
