"""Back-projection of depth maps into point clouds, split into the person and the background by the
mask.

A pixel ``(u, v)`` with depth ``d`` (z along the optical axis, scene units) is the camera-frame
point ``d K^-1 [u, v, 1]`` and the world point ``R_c d K^-1 [u, v, 1] + c`` (``cam_to_world = [R_c |
c]``).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter


def pixel_rays(intrinsics: np.ndarray, height: int, width: int) -> np.ndarray:
    """``(H, W, 3)`` camera-frame rays ``K^-1 [u, v, 1]`` (z = 1) of every pixel centre."""
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    return pix @ np.linalg.inv(intrinsics).T


def dilate_square(mask: np.ndarray, radius: int) -> np.ndarray:
    """``(H, W)`` bool: ``mask`` dilated by the ``(2 radius + 1)``-pixel square, zero outside the
    image; equal to ``scipy.ndimage.binary_dilation`` with that structure, as a separable maximum
    filter (about 1/8 of its time on a 320 x 240 frame, the per-frame cost that dominated the
    background and contact stages)."""
    if radius <= 0:
        return mask.astype(bool, copy=True)
    return maximum_filter(mask.astype(bool), size=2 * radius + 1, mode="constant", cval=0)


def depth_edges(depth: np.ndarray, rel: float, *, holes: bool = True) -> np.ndarray:
    """``(..., H, W)`` bool: the 3x3 range of valid depths exceeds ``rel`` times the local depth,
    or (``holes``) the pixel borders a pixel without depth."""
    valid = depth > 0
    size = (1,) * (depth.ndim - 2) + (3, 3)
    near = minimum_filter(np.where(valid, depth, np.inf), size=size)
    far = maximum_filter(depth, size=size)
    edge = far - near > rel * np.maximum(near, 1e-6)
    if holes:
        edge |= minimum_filter(valid.astype(np.uint8), size=size) == 0
    return valid & edge


def depth_normals(points_cam: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` unit normals of a back-projected depth map (cross product of central
    differences), oriented towards the camera; zero where undefined."""
    dx = np.zeros_like(points_cam)
    dy = np.zeros_like(points_cam)
    dx[:, 1:-1] = points_cam[:, 2:] - points_cam[:, :-2]
    dy[1:-1] = points_cam[2:] - points_cam[:-2]
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(norm > 1e-12, n / np.maximum(norm, 1e-12), 0.0)
    flip = np.sum(n * points_cam, axis=-1, keepdims=True) > 0
    return np.where(flip, -n, n)


def mask_box(mask: np.ndarray, pad: int) -> tuple[slice, slice] | None:
    """Row and column slices of the bounding box of ``mask (H, W)`` grown by ``pad`` pixels (None
    when the mask is empty)."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not len(rows):
        return None
    h, w = mask.shape
    return (
        slice(max(rows[0] - pad, 0), min(rows[-1] + pad + 1, h)),
        slice(max(cols[0] - pad, 0), min(cols[-1] + pad + 1, w)),
    )


def person_clouds(
    bundle, *, valid_idx: np.ndarray, edge_rel: float, max_points: int | None = None
) -> list[np.ndarray]:
    """Camera-frame person points ``(N_t, 3)`` (scene units) of each valid frame.

    Masked pixels with depth, minus flying pixels: depth edges among the masked pixels alone (so the
    true silhouette pixels stay). Only the mask's bounding box (grown by 2 pixels, enough for the
    3x3 edge test) is processed. With ``max_points``, every k-th of them (raster order, an even
    spatial subsample) so that at most ``max_points`` remain: the Chamfer terms are means, and a
    few hundred points per frame pin the scale and translation as well as thousands.
    """
    h, w = bundle.image_size
    rays = pixel_rays(bundle.intrinsics, h, w)
    out = []
    for t in valid_idx:
        m = bundle.mask[t]
        box = mask_box(m, 2)
        if box is None:
            out.append(np.zeros((0, 3)))
            continue
        d, m = bundle.depth[t][box].astype(np.float64), m[box]
        edge = depth_edges(np.where(m, d, 0.0), edge_rel, holes=False)
        keep = (d > 0) & m & ~edge
        pts = rays[box][keep] * d[keep][:, None]
        if max_points is not None and len(pts) > max_points:
            pts = pts[:: int(np.ceil(len(pts) / max_points))]
        out.append(pts)
    return out


def background_cloud(
    bundle,
    *,
    frames: np.ndarray,
    edge_rel: float,
    stride: int,
    voxel_units: float,
    mask_dilation_px: int,
    bounds_units: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """World points ``(M, 3)`` (scene units) and unit normals ``(M, 3)`` of the background.

    From the frames ``frames`` (the scene is static: a subset of the frames sees all of it), pixels
    outside the person mask dilated by ``mask_dilation_px``, off every depth edge (flying pixels),
    every ``stride``-th pixel; normals from central differences of the back-projected points on
    that ``stride`` grid (a longer baseline is less noisy), oriented to the camera. Points outside
    ``bounds_units`` (2, 3) are dropped, then one point per voxel of ``voxel_units`` remains (the
    mean of its points and normals).
    """
    h, w = bundle.image_size
    rays = pixel_rays(bundle.intrinsics, h, w)[::stride, ::stride]
    pts_all, nrm_all = [], []
    for t in frames:
        depth = bundle.depth[t]
        good = ~depth_edges(depth, edge_rel) & (depth > 0)
        m = bundle.mask[t]
        if m.any():
            good &= ~dilate_square(m, mask_dilation_px)
        good = good[::stride, ::stride]
        pts = rays * depth[::stride, ::stride, None].astype(np.float64)
        nrm = depth_normals(pts)
        ok = good & (np.abs(nrm).sum(axis=-1) > 0)
        if not ok.any():
            continue
        rot, pos = bundle.cam_to_world[t, :3, :3], bundle.cam_to_world[t, :3, 3]
        p_w = pts[ok] @ rot.T + pos
        n_w = nrm[ok] @ rot.T
        if bounds_units is not None:
            inside = np.all((p_w >= bounds_units[0]) & (p_w <= bounds_units[1]), axis=1)
            p_w, n_w = p_w[inside], n_w[inside]
        pts_all.append(p_w)
        nrm_all.append(n_w)
    if not pts_all:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return voxel_downsample(np.concatenate(pts_all), np.concatenate(nrm_all), voxel_units)


def voxel_downsample(
    points: np.ndarray, normals: np.ndarray, voxel: float
) -> tuple[np.ndarray, np.ndarray]:
    """One point per occupied voxel: the mean point and the normalised mean normal."""
    if not len(points):
        return points.copy(), normals.copy()
    cell = np.floor(points / voxel).astype(np.int64)
    cell -= cell.min(axis=0)
    dims = cell.max(axis=0) + 1
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]  # one integer per voxel
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    out_p = np.stack([np.bincount(inv, points[:, k]) for k in range(3)], axis=1)
    out_n = np.stack([np.bincount(inv, normals[:, k]) for k in range(3)], axis=1)
    out_p /= counts[:, None]
    nn = np.linalg.norm(out_n, axis=1, keepdims=True)
    keep = nn[:, 0] > 1e-6
    return out_p[keep], out_n[keep] / nn[keep]
