"""The scene's terrain as an mjlab sub-terrain: the floor plane and the collision geoms (boxes and
convex meshes) of ``mjlab_scene.json``, in the world coordinates of the reference motion.

mjlab's :class:`~mjlab.terrains.TerrainGenerator` places each sub-terrain patch by its corner and
adds the patch's corner position to every geom; :class:`MeshMimicSceneTerrainCfg` puts its geoms at
``world + size / 2`` in the patch and returns ``size / 2`` as the spawn origin, so that a 1 x 1 grid
(:func:`scene_terrain_cfg`) leaves them, and the env origin, exactly where the motion expects them
(the motion command adds ``env_origins`` to the reference).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mjlab.terrains import SubTerrainCfg, TerrainEntityCfg, TerrainGeneratorCfg
from mjlab.terrains.terrain_generator import TerrainGeometry, TerrainOutput

from meshmimic_mjlab.scene import load_scene_folder

TERRAIN_RGBA = (0.62, 0.56, 0.48, 1.0)
FLOOR_RGBA = (0.30, 0.33, 0.37, 1.0)
MARGIN = 2.0
"""Patch margin around the scene's bounds, m."""


def patch_size(bounds: np.ndarray, margin: float = MARGIN) -> tuple[float, float]:
    """A square patch centred on the world origin that holds ``bounds`` plus ``margin``."""
    half = float(np.max(np.abs(np.asarray(bounds)[:, :2]))) + margin
    return (2.0 * half, 2.0 * half)


@dataclass(kw_only=True)
class MeshMimicSceneTerrainCfg(SubTerrainCfg):
    """The terrain of a MeshMimic scene folder (``meshmimic export mjlab``)."""

    scene_dir: str = ""
    """The scene folder; empty: ``$MESHMIMIC_MJLAB_SCENE``."""

    def function(
        self, difficulty: float, spec: mujoco.MjSpec, rng: np.random.Generator
    ) -> TerrainOutput:
        del difficulty, rng  # the scene is fixed
        scene = load_scene_folder(self.scene_dir or None)
        body = spec.body("terrain")
        shift = np.array([self.size[0] / 2.0, self.size[1] / 2.0, 0.0])
        contact = scene.contact
        out: list[TerrainGeometry] = []

        def _contact(geom) -> None:
            geom.condim = int(contact["condim"])
            geom.friction = list(contact["friction"])
            geom.solref = list(contact["solref"])
            geom.contype, geom.conaffinity = 1, 1

        if scene.has_floor:
            z = float(scene.doc["floor"].get("z", 0.0))
            floor = body.add_geom(
                name="floor",
                type=mujoco.mjtGeom.mjGEOM_PLANE,
                size=(0.0, 0.0, 0.05),
                pos=(shift[0], shift[1], z),
                rgba=FLOOR_RGBA,
            )
            _contact(floor)
            out.append(TerrainGeometry(geom=floor))
        for g in scene.geoms:
            name = f"meshmimic_{g['name']}"
            pos = np.asarray(g["pos"], dtype=np.float64) + shift
            if g["type"] == "box":
                geom = body.add_geom(
                    name=name,
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=tuple(g["size"]),
                    pos=tuple(pos),
                    quat=tuple(g["quat"]),
                    rgba=TERRAIN_RGBA,
                )
            else:
                spec.add_mesh(name=name, file=str(scene.mesh_file(g)))
                geom = body.add_geom(
                    name=name,
                    type=mujoco.mjtGeom.mjGEOM_MESH,
                    meshname=name,
                    pos=tuple(pos),
                    quat=tuple(g["quat"]),
                    rgba=TERRAIN_RGBA,
                )
            _contact(geom)
            out.append(TerrainGeometry(geom=geom))
        return TerrainOutput(origin=shift.copy(), geometries=out)


def scene_terrain_cfg(scene_dir: str = "", bounds: np.ndarray | None = None) -> TerrainEntityCfg:
    """mjlab's terrain entity for the scene: a 1 x 1 generator grid of
    :class:`MeshMimicSceneTerrainCfg` without border, centred on the world origin."""
    size = patch_size(bounds) if bounds is not None else (20.0, 20.0)
    return TerrainEntityCfg(
        terrain_type="generator",
        terrain_generator=TerrainGeneratorCfg(
            seed=0,
            size=size,
            num_rows=1,
            num_cols=1,
            border_width=0.0,
            color_scheme="none",
            sub_terrains={"meshmimic": MeshMimicSceneTerrainCfg(scene_dir=scene_dir, size=size)},
        ),
        textures=(),
        materials=(),
    )
