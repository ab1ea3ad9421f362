"""Contact pixels: scene pixels in a band around the person where body and scene meet.

Method (per frame):

1. band = morphological gradient of the person mask (``dilate(M, r) - erode(M, r)``), outside the mask;
2. depth edges ``E`` (the 3x3 depth range exceeds ``depth_edge_rel`` of the depth): where the person's
   silhouette jumps in depth to a far background, body and scene do not touch;
3. contact pixels = band AND valid depth, minus ``dilate(E, edge_exclusion_px)`` (the exclusion region).

Where the body touches a surface the depth is continuous across the silhouette, so the remaining band pixels
lie on the scene right next to the body. Each is paired with the nearest body point after alignment if that is
within ``contact_max_dist``.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_dilation, binary_erosion


def contact_pixels(mask: np.ndarray, depth: np.ndarray, edges: np.ndarray, *, band_px: int,
                   exclusion_px: int) -> np.ndarray:
    """``(H, W)`` bool contact pixels of one frame (see the module docstring)."""
    s = np.ones((2 * band_px + 1,) * 2, bool)
    band = binary_dilation(mask, s) & ~binary_erosion(mask, s)
    excl = binary_dilation(edges, np.ones((2 * exclusion_px + 1,) * 2, bool)) if exclusion_px > 0 else edges
    return band & ~mask & (depth > 0) & ~excl
