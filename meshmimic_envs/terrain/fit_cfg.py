"""The settings of terrain fitting (:func:`meshmimic_envs.terrain.fit.fit_terrain`), in a module
of their own so that the plane and the solid stages share them without a cycle."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(kw_only=True)
class FitCfg:
    """Settings of :func:`fit_terrain`."""

    name: str = "fitted"
    """Name of the fitted terrain."""
    noise: float = 0.02
    """Expected standard deviation of the points' noise, m (sets the plane tolerance)."""
    plane_tol: float | None = None
    """Inlier distance to a plane, m (default 2.5 * noise)."""
    normal_tol_deg: float = 25.0
    """Largest angle between a point's normal and its plane's normal, deg."""
    normal_k: int = 30
    """Neighbours used for PCA normals."""
    outlier_k: int = 12
    """Neighbour rank whose distance flags outliers."""
    outlier_ratio: float = 2.5
    """A point is an outlier if its outlier_k-th neighbour is farther than this times the median."""
    ransac_iterations: int = 200
    """Hypotheses per extracted plane."""
    aligned_preference: float = 0.7
    """A horizontal/vertical hypothesis wins if it scores this fraction of the best free one
    (a free plane through the edges of two tops at different heights can out-score each top)."""
    local_refinements: int = 4
    """Best free and best gravity-aligned hypotheses refined per plane (LO-RANSAC)."""
    ransac_subset: int = 3000
    """Points scored per hypothesis (a random subset of the remaining ones)."""
    min_plane_points: int = 80
    """Smallest planar region kept, points."""
    min_region_width: float = 0.05
    """Narrowest planar region kept (its 5-95% width across), m; rejects slivers along edges."""
    min_top_width: float = 0.15
    """Narrowest horizontal region made into a box top, m (narrower ones are edge slivers)."""
    min_ramp_width: float = 0.25
    """Narrowest sloped region made into a ramp, m (blurred edges between faces look sloped)."""
    max_planes: int = 40
    """Most planes extracted."""
    cluster_cell: float = 0.04
    """Raster cell for splitting a plane's inliers into connected regions, m."""
    horizontal_deg: float = 4.0
    """Regions tilted less than this are horizontal (ground or box tops), deg."""
    vertical_deg: float = 12.0
    """Regions within this of vertical are walls, deg."""
    max_slope_deg: float = 45.0
    """Steeper non-vertical regions are not used as ramps, deg."""
    min_box_height: float = 0.04
    """Tops lower than this above the ground are part of the ground, m."""
    ground_tol: float = 0.05
    """The fit has a ground plane z = 0 if the ground is found within this of z = 0, m."""
    max_slab_thickness: float = 0.3
    """Two parallel sloped regions closer than this (m) are the top and underside of one slab."""
    wall_search: float = 0.12
    """How far (m) from a top's edge estimate a parallel wall may lie to define that side."""
    edge_bin: float = 0.01
    """Histogram bin of the half-density edge estimate, m."""
    seed: int = 0
    """Random seed of RANSAC."""
