"""The critic's terrain height scan: a raster of the terrain's heights sampled once, and the
scan grid's raster cells precomputed for :data:`SCAN_YAW_BINS` torso yaws (the step kernel
gathers them, ``envs/kernel.py``)."""

from __future__ import annotations

import math

import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.terrain import sample_heights

SCAN_YAW_BINS = 256
"""Torso yaw bins of the precomputed height-scan cells."""


class HeightRaster:
    """The terrain's heights sampled once (``sample_heights``) on a ``resolution`` grid over the
    terrain's solids and the torso path of the clip, plus ``margin``, and the scan grid
    (``scan_size`` x ``scan_size`` points ``scan_spacing`` apart, torso-yaw frame) as flat raster
    offsets per yaw bin relative to the torso's cell. Read-only after construction: the robots of
    a batch share one.

    Attributes: ``raster (ny, nx)`` m, ``flat`` (its ravel), ``stride`` (nx), ``res`` m,
    ``corner (2,)`` (cell ``(i, j)`` covers ``corner + [i, i + 1) * res``), ``max_index (2,)``,
    ``shape`` ``(nx, ny)``, ``scan_offsets (n*n, 2)`` m, ``cells (SCAN_YAW_BINS, n*n)``,
    ``margin`` (cells the grid reaches from the torso's), ``grid`` ``(x0, y0, res, margin, nx,
    ny)`` as Python numbers."""

    def __init__(
        self,
        terrain,
        torso_xy: np.ndarray,
        *,
        resolution: float,
        margin: float,
        scan_size: int,
        scan_spacing: float,
    ):
        xy = torso_xy  # (T, 2) m
        bounds = np.asarray(terrain.bounds(), dtype=float)  # (2, 3)
        lo = np.minimum(xy.min(axis=0), bounds[0, :2]) - margin
        hi = np.maximum(xy.max(axis=0), bounds[1, :2]) + margin
        res = resolution
        xs, ys = np.arange(lo[0], hi[0] + res, res), np.arange(lo[1], hi[1] + res, res)
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
        heights = np.asarray(sample_heights(terrain, pts), dtype=np.float64)
        self.raster = np.ascontiguousarray(heights.reshape(gx.shape))  # (ny, nx) m
        self.flat, self.stride = self.raster.ravel(), self.raster.shape[1]
        self.res = res
        # cell (i, j) covers corner + [i, i + 1) * res: the nearest sample is a floor division
        self.corner = np.array([xs[0], ys[0]]) - 0.5 * res
        self.max_index = np.array([len(xs) - 1, len(ys) - 1], dtype=np.float64)
        g = (np.arange(scan_size) - (scan_size - 1) / 2) * scan_spacing
        gx, gy = np.meshgrid(g, g, indexing="xy")
        self.scan_offsets = np.stack([gx.ravel(), gy.ravel()], axis=1)  # (n*n, 2) yaw frame
        self.shape = (self.raster.shape[1], self.raster.shape[0])  # (nx, ny)
        yaws = np.arange(SCAN_YAW_BINS) * (2 * np.pi / SCAN_YAW_BINS)
        c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
        ox, oy = self.scan_offsets[:, 0], self.scan_offsets[:, 1]
        di = np.rint((c * ox - s * oy) / res).astype(np.intp)  # (bins, N)
        dj = np.rint((s * ox + c * oy) / res).astype(np.intp)
        self.cells = np.ascontiguousarray(dj * self.shape[0] + di, dtype=np.int64)
        self.margin = int(max(np.abs(di).max(), np.abs(dj).max())) + 1
        (x0, y0), (nx, ny) = self.corner.tolist(), self.shape
        self.grid = (x0, y0, float(res), self.margin, int(nx), int(ny))
        if 2 * self.margin + 1 > min(self.shape):
            raise InvalidConfig("height_raster_margin is too small for the height scan grid")

    def heights(self, points_xy: np.ndarray) -> np.ndarray:
        """Terrain surface height (m) at ``points_xy (N, 2)``: nearest cell of the raster."""
        idx = (points_xy - self.corner) * (1.0 / self.res)
        np.clip(idx, 0.0, self.max_index, out=idx)
        idx = idx.astype(np.intp)
        return self.flat[idx[:, 1] * self.stride + idx[:, 0]]


class HeightScan:
    """The height-scan part of :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv` (a mixin over
    ``height_raster``, a :class:`HeightRaster`, and the robot's readout): the height queries."""

    def terrain_heights(self, points_xy: np.ndarray) -> np.ndarray:
        """Terrain surface height (m) at ``points_xy (N, 2)``: nearest cell of the height raster."""
        return self.height_raster.heights(points_xy)

    def scan_points_xy(self) -> np.ndarray:
        """The critic's height-scan points (N, 2), world xy: the grid turned by the torso's yaw."""
        c, s = self.anchor_mat_w[:2, 0].tolist()
        norm = math.hypot(c, s) or 1.0
        rot = np.array([[c / norm, s / norm], [-s / norm, c / norm]])  # row vectors: p @ rot = Rz p
        return self.height_raster.scan_offsets @ rot + self.anchor_pos_w[:2]

    def scan_heights(self) -> np.ndarray:
        """Terrain heights (m) near :meth:`scan_points_xy`, fast: the grid's raster cells are
        precomputed for :data:`SCAN_YAW_BINS` torso yaws; a point lands within one cell plus
        ``0.7 m * pi / bins`` of its exact place (under 3 cm per axis). The result is read-only and
        reused while the torso stays in the same raster cell and yaw bin."""
        hr = self.height_raster
        # torso x, y and R_a[0, 0], R_a[1, 0] of the last readout
        x, y, c, sn = self._block[[0, 1, 7, 8]].tolist()
        k = int(round(math.atan2(sn, c) * (SCAN_YAW_BINS / (2 * math.pi)))) % SCAN_YAW_BINS
        # Python floats and ints throughout: NumPy scalars cost several times more
        x0, y0, res, m, nx, ny = hr.grid
        i = min(max(int((x - x0) / res), m), nx - 1 - m)
        j = min(max(int((y - y0) / res), m), ny - 1 - m)
        key = (k, j * nx + i)
        if key != self._scan_key:  # the torso moved to another cell or yaw bin: gather anew
            self._scan_key = key
            self._scan_last = hr.flat.take(hr.cells[k] + key[1])
            self._scan_last.flags.writeable = False  # shared by later calls with the same key
        return self._scan_last
