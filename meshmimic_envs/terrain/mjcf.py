"""MuJoCo composition: a world with a floor, the terrain's solids under ``terrain/`` and the G1
under ``robot/``.

Built with ``mujoco.MjSpec``: boxes become box geoms (exact, no decomposition); other solids become
box geoms when they are boxes in any orientation (e.g. the tilted ramp of climbing sequence 4),
convex mesh geoms when convex, and coacd convex pieces
(:func:`~meshmimic_envs.terrain.decompose.decompose_convex`) otherwise. The robot spec is attached
under the prefix ``robot/`` (joints ``robot/left_hip_pitch_joint``, bodies ``robot/pelvis``) and its
physics options are copied to the world, since attaching does not carry them over.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from meshmimic_envs.atomic import write_text_atomic
from meshmimic_envs.robots.g1 import g1_spec
from meshmimic_envs.terrain.decompose import decompose_convex, is_convex_solid
from meshmimic_envs.terrain.primitives import matrix_to_quat, oriented_box
from meshmimic_envs.terrain.terrain import Terrain

TERRAIN_PREFIX = "terrain/"
ROBOT_PREFIX = "robot/"
TERRAIN_FRICTION = (1.0, 0.005, 0.0001)
"""Sliding (-), torsional (m) and rolling (m) friction of the floor and terrain geoms."""
TERRAIN_SOLREF = (0.02, 1.0)
"""Contact time constant (s) and damping ratio of the floor and terrain geoms (MuJoCo's default)."""
TERRAIN_RGBA = (0.62, 0.56, 0.48, 1.0)

_OPTION_FIELDS = (
    "timestep",
    "integrator",
    "solver",
    "iterations",
    "ls_iterations",
    "cone",
    "gravity",
    "noslip_iterations",
    "tolerance",
    "impratio",
    "jacobian",
)


def _contact(geom, condim: int = 3) -> None:
    geom.condim = condim
    geom.friction = list(TERRAIN_FRICTION)
    geom.solref = list(TERRAIN_SOLREF)
    geom.contype, geom.conaffinity = 1, 1


def _write_obj(path: Path, mesh: trimesh.Trimesh) -> None:
    """Write ``mesh`` atomically unless ``path`` already holds the same text (so envs built from a
    shipped, possibly read-only scene folder write nothing)."""
    text = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False)
    try:
        if path.is_file() and path.read_text() == text:
            return
        write_text_atomic(path, text)
    except OSError as exc:
        warnings.warn(f"could not write collision piece {path}: {exc}", stacklevel=3)


def add_terrain(
    spec: mujoco.MjSpec,
    terrain: Terrain,
    *,
    collision_dir: str | Path | None = None,
    coacd_cache_dir: str | Path | None = None,
) -> list[str]:
    """Add the terrain's solids as static geoms named ``terrain/...`` to ``spec``'s world; returns
    the names.

    With ``collision_dir``, every collision piece is also written there as ``<geom name>.obj``
    (without the prefix), the scene format's ``collision/`` folder; files that already hold the same
    piece are left alone, and an unwritable folder only warns (the geoms do not depend on it).
    """
    world = spec.worldbody
    names: list[str] = []
    pieces: dict[str, trimesh.Trimesh] = {}
    for i, box in enumerate(terrain.boxes):
        name = f"{TERRAIN_PREFIX}box_{i}"
        geom = world.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(box.half_extents),
            pos=list(box.center),
            quat=list(box.quat),
            rgba=list(TERRAIN_RGBA),
        )
        _contact(geom)
        names.append(name)
        pieces[name] = box.to_mesh()
    for i, mesh in enumerate(terrain.meshes):
        as_box = oriented_box(mesh)
        if as_box is not None:
            center, half, rot = as_box
            quat = matrix_to_quat(rot)
            name = f"{TERRAIN_PREFIX}solid_{i}"
            geom = world.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=half.tolist(),
                pos=center.tolist(),
                quat=quat.tolist(),
                rgba=list(TERRAIN_RGBA),
            )
            _contact(geom)
            names.append(name)
            pieces[name] = mesh
            continue
        convex = (
            [mesh] if is_convex_solid(mesh) else decompose_convex(mesh, cache_dir=coacd_cache_dir)
        )
        for k, piece in enumerate(convex):
            name = f"{TERRAIN_PREFIX}solid_{i}_{k}"
            spec.add_mesh(
                name=name,
                uservert=np.asarray(piece.vertices, np.float32).ravel().tolist(),
                userface=np.asarray(piece.faces, np.int32).ravel().tolist(),
            )
            geom = world.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, rgba=list(TERRAIN_RGBA)
            )
            _contact(geom)
            names.append(name)
            pieces[name] = piece
    if collision_dir is not None:
        out = Path(collision_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            warnings.warn(f"could not create {out}: {exc}", stacklevel=2)
            return names
        for name, piece in pieces.items():
            _write_obj(out / f"{name.removeprefix(TERRAIN_PREFIX)}.obj", piece)
    return names


def compose_scene(
    terrain: Terrain,
    *,
    robot_spec: mujoco.MjSpec | None = None,
    floor: bool = True,
    collision_dir: str | Path | None = None,
    robot: bool = True,
    coacd_cache_dir: str | Path | None = None,
) -> mujoco.MjSpec:
    """A MuJoCo world: floor plane ``floor`` (z = 0), terrain geoms ``terrain/*`` and the robot
    under ``robot/``.

    ``robot_spec`` defaults to :func:`meshmimic_envs.robots.g1.g1_spec` (``robot=False`` leaves the
    robot out); its physics options (timestep, integrator, solver, cone, ...) become the world's.
    Floor and terrain geoms collide with everything (contype = conaffinity = 1) with condim 3,
    friction :data:`TERRAIN_FRICTION` and solref :data:`TERRAIN_SOLREF`. Compile the result with
    ``spec.compile()``.
    """
    spec = mujoco.MjSpec()
    spec.modelname = f"meshmimic_{terrain.name}"
    if robot and robot_spec is None:
        robot_spec = g1_spec()
    if robot_spec is not None and robot:
        for name in _OPTION_FIELDS:
            setattr(spec.option, name, getattr(robot_spec.option, name))
    else:
        spec.option.timestep = 0.005
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    spec.worldbody.add_light(
        name="sun",
        pos=[0, 0, 6],
        dir=[0.2, 0.2, -1.0],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )
    if floor:
        spec.add_texture(
            name="floor_grid",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            width=256,
            height=256,
            rgb1=[0.32, 0.36, 0.40],
            rgb2=[0.26, 0.29, 0.33],
        )
        mat = spec.add_material(name="floor_grid", texrepeat=[2, 2], reflectance=0.0)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_grid"
        geom = spec.worldbody.add_geom(
            name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], material="floor_grid"
        )
        _contact(geom)
    add_terrain(spec, terrain, collision_dir=collision_dir, coacd_cache_dir=coacd_cache_dir)
    if robot and robot_spec is not None:
        frame = spec.worldbody.add_frame(name="robot_mount")
        spec.attach(robot_spec, prefix=ROBOT_PREFIX, frame=frame)
    return spec
