"""Terrain: planar primitives, exact SDF, TSDF, heights, convex pieces and MuJoCo composition.

Public API (others code against it; see docs/terrain.md)::

    from meshmimic_envs.terrain import (Terrain, Box, sample_heights, chamfer_distance, TSDF,
                                        fit_terrain, compose_scene)
"""

from meshmimic_envs.terrain.chamfer import chamfer_distance
from meshmimic_envs.terrain.decompose import decompose_convex
from meshmimic_envs.terrain.fit import FitCfg, fit_terrain
from meshmimic_envs.terrain.heights import height_grid, sample_heights
from meshmimic_envs.terrain.mjcf import compose_scene
from meshmimic_envs.terrain.primitives import (
    Box,
    PlanarPolygon,
    box_from_mesh,
    platform,
    ramp,
    steps,
)
from meshmimic_envs.terrain.terrain import Terrain
from meshmimic_envs.terrain.tsdf import TSDF

__all__ = [
    "TSDF",
    "Box",
    "FitCfg",
    "PlanarPolygon",
    "Terrain",
    "box_from_mesh",
    "chamfer_distance",
    "compose_scene",
    "decompose_convex",
    "fit_terrain",
    "height_grid",
    "platform",
    "ramp",
    "sample_heights",
    "steps",
]
