"""The critic's terrain height scan: a raster of the terrain's heights sampled once, and the
scan grid's raster cells precomputed for :data:`SCAN_YAW_BINS` torso yaws (the step kernel
gathers them, ``envs/kernel.py``)."""

from __future__ import annotations

import math

import numpy as np

from meshmimic_envs.errors import InvalidConfig

SCAN_YAW_BINS = 256
"""Torso yaw bins of the precomputed height-scan cells."""


class HeightScan:
    """The height-scan part of :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv` (a mixin over
    its attributes): the height raster (shared by the robots of a batch), the scan cells and the
    height queries."""

    def _build_height_raster(self, sample_heights) -> None:
        """Sample the terrain height once (``sample_heights``) on a ``height_raster_resolution``
        grid over the solids and the torso path of the clip, plus ``height_raster_margin``."""
        cfg = self.cfg
        xy = self.ref.body_pos_w[:, self.anchor, :2]
        bounds = np.asarray(self.scene.terrain.bounds(), dtype=float)  # (2, 3)
        lo = np.minimum(xy.min(axis=0), bounds[0, :2]) - cfg.height_raster_margin
        hi = np.maximum(xy.max(axis=0), bounds[1, :2]) + cfg.height_raster_margin
        res = cfg.height_raster_resolution
        xs, ys = np.arange(lo[0], hi[0] + res, res), np.arange(lo[1], hi[1] + res, res)
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
        heights = np.asarray(sample_heights(self.scene.terrain, pts), dtype=np.float64)
        self._raster = np.ascontiguousarray(heights.reshape(gx.shape))  # (ny, nx) m
        self._raster_flat, self._raster_stride = self._raster.ravel(), self._raster.shape[1]
        self._raster_res = res
        # cell (i, j) covers corner + [i, i + 1) * res: the nearest sample is a floor division
        self._raster_corner = np.array([xs[0], ys[0]]) - 0.5 * res
        self._raster_max = np.array([len(xs) - 1, len(ys) - 1], dtype=np.float64)

    def _precompute_scan_cells(self) -> None:
        """Flat raster offsets (yaw bin, point) of the scan grid relative to the torso's cell."""
        res = self._raster_res
        self._raster_shape = (self._raster.shape[1], self._raster.shape[0])  # (nx, ny)
        yaws = np.arange(SCAN_YAW_BINS) * (2 * np.pi / SCAN_YAW_BINS)
        c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
        ox, oy = self._scan_offsets[:, 0], self._scan_offsets[:, 1]
        di = np.rint((c * ox - s * oy) / res).astype(np.intp)  # (bins, N)
        dj = np.rint((s * ox + c * oy) / res).astype(np.intp)
        self._scan_cells = np.ascontiguousarray(dj * self._raster_shape[0] + di, dtype=np.int64)
        self._scan_margin = int(max(np.abs(di).max(), np.abs(dj).max())) + 1
        (x0, y0), (nx, ny) = self._raster_corner.tolist(), self._raster_shape
        self._scan_grid = (x0, y0, float(res), self._scan_margin, int(nx), int(ny))
        if 2 * self._scan_margin + 1 > min(self._raster_shape):
            raise InvalidConfig("height_raster_margin is too small for the height scan grid")

    def terrain_heights(self, points_xy: np.ndarray) -> np.ndarray:
        """Terrain surface height (m) at ``points_xy (N, 2)``: nearest cell of the height raster."""
        idx = (points_xy - self._raster_corner) * (1.0 / self._raster_res)
        np.clip(idx, 0.0, self._raster_max, out=idx)
        idx = idx.astype(np.intp)
        return self._raster_flat[idx[:, 1] * self._raster_stride + idx[:, 0]]

    def scan_points_xy(self) -> np.ndarray:
        """The critic's height-scan points (N, 2), world xy: the grid turned by the torso's yaw."""
        c, s = self.anchor_mat_w[:2, 0].tolist()
        norm = math.hypot(c, s) or 1.0
        rot = np.array([[c / norm, s / norm], [-s / norm, c / norm]])  # row vectors: p @ rot = Rz p
        return self._scan_offsets @ rot + self.anchor_pos_w[:2]

    def scan_heights(self) -> np.ndarray:
        """Terrain heights (m) near :meth:`scan_points_xy`, fast: the grid's raster cells are
        precomputed for :data:`SCAN_YAW_BINS` torso yaws; a point lands within one cell plus
        ``0.7 m * pi / bins`` of its exact place (under 3 cm per axis). The result is read-only and
        reused while the torso stays in the same raster cell and yaw bin."""
        # torso x, y and R_a[0, 0], R_a[1, 0] of the last readout
        x, y, c, sn = self._block[[0, 1, 7, 8]].tolist()
        k = int(round(math.atan2(sn, c) * (SCAN_YAW_BINS / (2 * math.pi)))) % SCAN_YAW_BINS
        # Python floats and ints throughout: NumPy scalars cost several times more
        x0, y0, res, m, nx, ny = self._scan_grid
        i = min(max(int((x - x0) / res), m), nx - 1 - m)
        j = min(max(int((y - y0) / res), m), ny - 1 - m)
        key = (k, j * nx + i)
        if key != self._scan_key:  # the torso moved to another cell or yaw bin: gather anew
            self._scan_key = key
            self._scan_last = self._raster_flat.take(self._scan_cells[k] + key[1])
            self._scan_last.flags.writeable = False  # shared by later calls with the same key
        return self._scan_last
