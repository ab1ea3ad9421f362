"""Back-projection of depth maps into point clouds, split into the person and the background by the
mask.

A pixel ``(u, v)`` with depth ``d`` (z along the optical axis, scene units) is the camera-frame
point ``d K^-1 [u, v, 1]`` and the world point ``R_c d K^-1 [u, v, 1] + c`` (``cam_to_world = [R_c |
c]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_dilation, maximum_filter, minimum_filter


def pixel_rays(intrinsics: np.ndarray, height: int, width: int) -> np.ndarray:
    """``(H, W, 3)`` camera-frame rays ``K^-1 [u, v, 1]`` (z = 1) of every pixel centre."""
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    return pix @ np.linalg.inv(intrinsics).T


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


@dataclass(frozen=True, eq=False)
class Clouds:
    """The person's and the background's points of a bundle, in scene units.

    Attributes:
        person_cam: per valid frame, ``(N_t, 3)`` camera-frame person points (masked; flying pixels,
            i.e. depth edges among the masked pixels alone, removed).
        background_w: ``(M, 3)`` world points of the background (voxel-downsampled, edges removed).
        background_n: ``(M, 3)`` their unit normals (world frame).
        edges: ``(V, H, W)`` depth-edge maps of the valid frames.
    """

    person_cam: list
    background_w: np.ndarray
    background_n: np.ndarray
    edges: np.ndarray


def split_clouds(
    bundle,
    *,
    valid_idx: np.ndarray,
    edge_rel: float,
    stride: int,
    voxel_units: float,
    mask_dilation_px: int,
) -> Clouds:
    """Back-project the valid frames of ``bundle`` and split person / background by the mask.

    Flying pixels sit on depth edges: the background drops every edge pixel; the person drops pixels
    whose depth jumps with respect to the other masked pixels (so its true silhouette pixels stay).
    The background keeps pixels outside the person mask dilated by ``mask_dilation_px``, every
    ``stride``-th pixel, then one point per voxel of ``voxel_units`` (scene units; the mean of the
    voxel's points and normals).
    """
    h, w = bundle.image_size
    rays = pixel_rays(bundle.intrinsics, h, w)
    depth = bundle.depth[valid_idx]
    edges = depth_edges(depth, edge_rel)
    person_edges = depth_edges(np.where(bundle.mask[valid_idx], depth, 0), edge_rel, holes=False)
    person, bg_pts, bg_nrm = [], [], []
    struct = np.ones((2 * mask_dilation_px + 1,) * 2, bool)
    sub = np.zeros((h, w), bool)
    sub[::stride, ::stride] = True
    for i, t in enumerate(valid_idx):
        d = depth[i]
        pts = rays * d[..., None]
        good = (d > 0) & ~edges[i]
        m = bundle.mask[t]
        person.append(pts[(d > 0) & m & ~person_edges[i]])
        bg = good & ~binary_dilation(m, struct) & sub
        if bg.any():
            nrm = depth_normals(pts)
            rot, pos = bundle.cam_to_world[t, :3, :3], bundle.cam_to_world[t, :3, 3]
            ok = bg & (np.linalg.norm(nrm, axis=-1) > 0)
            bg_pts.append(pts[ok] @ rot.T + pos)
            bg_nrm.append(nrm[ok] @ rot.T)
    if bg_pts:
        pts_w, nrm_w = voxel_downsample(np.concatenate(bg_pts), np.concatenate(bg_nrm), voxel_units)
    else:
        pts_w, nrm_w = np.zeros((0, 3)), np.zeros((0, 3))
    return Clouds(person_cam=person, background_w=pts_w, background_n=nrm_w, edges=edges)


def voxel_downsample(
    points: np.ndarray, normals: np.ndarray, voxel: float
) -> tuple[np.ndarray, np.ndarray]:
    """One point per occupied voxel: the mean point and the normalised mean normal."""
    keys = np.floor(points / voxel).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    out_p = np.zeros((len(counts), 3))
    out_n = np.zeros((len(counts), 3))
    np.add.at(out_p, inv, points)
    np.add.at(out_n, inv, normals)
    out_p /= counts[:, None]
    nn = np.linalg.norm(out_n, axis=1, keepdims=True)
    keep = nn[:, 0] > 1e-6
    return out_p[keep], out_n[keep] / nn[keep]
