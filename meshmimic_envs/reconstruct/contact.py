"""Contact pixels: scene pixels in a band around the person where body and scene meet.

Method (per frame, ``M`` the person mask, ``D`` the depth):

1. band = morphological gradient of the mask, outside it: ``dilate(M, r) & ~M`` with valid depth;
2. depth edges between person and scene: a band pixel touches the body only where its depth lies
within the
   range of the person depths around it (``min/max`` filters of the masked depth over the band
   radius) widened by ``depth_edge_rel`` of the depth; where the silhouette jumps in depth to a
   farther (or nearer) surface, body and scene do not touch;
3. minus the exclusion region: the scene's own depth edges (computed with the person removed: box
edges
   against the far ground, flying pixels), dilated by ``edge_exclusion_px``, whose depth is
   unreliable.

Where the body touches a surface the depth is continuous across the silhouette, so the remaining
band pixels lie on the scene right next to the body. Each is paired with the nearest body point
after alignment if that is within ``contact_max_dist``.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter

from meshmimic_envs.reconstruct.backproject import depth_edges, dilate_square


def contact_pixels(
    mask: np.ndarray, depth: np.ndarray, *, band_px: int, edge_rel: float, exclusion_px: int
) -> np.ndarray:
    """``(H, W)`` bool contact pixels of one frame (see the module docstring)."""
    size = 2 * band_px + 1
    band = dilate_square(mask, band_px) & ~mask & (depth > 0)
    person = np.where(mask & (depth > 0), depth, np.nan)
    p_max = maximum_filter(np.nan_to_num(person, nan=0.0), size=size)
    p_min = minimum_filter(np.nan_to_num(person, nan=np.inf), size=size)
    tol = edge_rel * depth
    continuous = (depth >= p_min - tol) & (depth <= p_max + tol)
    scene_edges = depth_edges(np.where(mask, 0.0, depth), edge_rel, holes=False)
    if exclusion_px > 0:
        scene_edges = dilate_square(scene_edges, exclusion_px)
    return band & continuous & ~scene_edges
