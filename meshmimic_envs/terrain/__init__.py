"""Terrain: planar primitives, exact SDF, TSDF, heights, convex pieces and MuJoCo composition.

Public API (others code against it; see docs/terrain.md)::

    from meshmimic_envs.terrain import (Terrain, Box, sample_heights, chamfer_distance, TSDF,
                                        fit_terrain, compose_scene)
"""

from meshmimic_envs.terrain.decompose import decompose_convex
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

__all__ = [
    "Box",
    "PlanarPolygon",
    "Terrain",
    "box_from_mesh",
    "compose_scene",
    "decompose_convex",
    "height_grid",
    "platform",
    "ramp",
    "sample_heights",
    "steps",
]

try:  # the later pieces of the package; the core above never depends on them
    from meshmimic_envs.terrain.chamfer import chamfer_distance  # noqa: F401
    from meshmimic_envs.terrain.fit import FitCfg, fit_terrain  # noqa: F401
    from meshmimic_envs.terrain.tsdf import TSDF  # noqa: F401

    __all__ += ["FitCfg", "TSDF", "chamfer_distance", "fit_terrain"]
except ModuleNotFoundError as _exc:  # pragma: no cover
    if not (_exc.name or "").startswith("meshmimic_envs.terrain"):
        raise
