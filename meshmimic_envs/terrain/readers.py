"""Reading terrain inputs from files: closed meshes (OBJ/STL/PLY) and point clouds (NPY/PLY/XYZ).

Every failure raises :class:`~meshmimic_envs.errors.InvalidTerrain` naming the file and what is
wrong with it. Meshes are repaired where that is safe (merged duplicate vertices, dropped degenerate
faces, filled small holes, consistent outward winding); a mesh that is still open after that is
refused.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from meshmimic_envs.errors import InvalidTerrain
from meshmimic_envs.npio import load_npy

MESH_FORMATS = (".obj", ".stl", ".ply")
POINT_FORMATS = (".npy", ".ply", ".xyz", ".txt", ".csv")


def _existing(path: str | Path) -> Path:
    path = Path(path)
    if path.exists() and not path.is_file():
        kind = "a folder" if path.is_dir() else "not a regular file"
        raise InvalidTerrain(f"{path}: is {kind}, expected a file")
    if not path.is_file():
        raise InvalidTerrain(f"{path}: no such file")
    return path


MIN_POINTS = 3
"""Fewest points a point cloud may hold (a plane needs three)."""
MAX_COORD_M = 1e5
"""Largest coordinate magnitude accepted in a terrain input, m (beyond it the units are wrong)."""


def load_mesh_file(path: str | Path) -> trimesh.Trimesh:
    """Read a triangle mesh (all its geometry merged) from an OBJ/STL/PLY file, in metres, z up."""
    path = _existing(path)
    if path.suffix.lower() not in MESH_FORMATS:
        raise InvalidTerrain(
            f"{path}: unknown mesh format {path.suffix!r}; valid formats: "
            + ", ".join(MESH_FORMATS)
        )
    try:
        # unprocessed first: processing drops NaN vertices and their faces, which would hide them
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds on corrupt files
        raise InvalidTerrain(f"{path}: could not be read as a mesh: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InvalidTerrain(f"{path}: holds no triangles")
    if not np.isfinite(mesh.vertices).all():
        row = int(np.argwhere(~np.isfinite(mesh.vertices))[0][0])
        raise InvalidTerrain(f"{path}: vertex {row} holds NaN or inf")
    try:
        mesh.process()
    except Exception as exc:
        raise InvalidTerrain(f"{path}: could not be read as a mesh: {exc}") from exc
    if np.abs(mesh.vertices).max() > MAX_COORD_M:
        raise InvalidTerrain(
            f"{path}: vertex coordinates up to {np.abs(mesh.vertices).max():.3g} m; terrains are "
            f"in metres, within {MAX_COORD_M:g} m of the origin"
        )
    return mesh


def repaired_solid(mesh: trimesh.Trimesh, where: str) -> trimesh.Trimesh:
    """A watertight copy of ``mesh`` with outward normals, or :class:`InvalidTerrain` naming
    ``where``."""
    mesh = mesh.copy()
    if not np.isfinite(mesh.vertices).all():
        raise InvalidTerrain(f"{where}: vertices hold NaN or inf")
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < 4:
        raise InvalidTerrain(
            f"{where}: a solid needs at least 4 non-degenerate faces, got {len(mesh.faces)}"
        )
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        raise InvalidTerrain(
            f"{where}: the mesh is not watertight (open boundary edges) and could not be "
            "repaired by filling holes; close it or give its points to fit_terrain instead"
        )
    trimesh.repair.fix_normals(mesh)
    if mesh.volume <= 1e-12:
        raise InvalidTerrain(f"{where}: the mesh encloses no volume ({mesh.volume:.3g} m^3)")
    return mesh


def load_points_file(path: str | Path) -> np.ndarray:
    """Read a point cloud (N, 3) in metres, z up, from ``.npy`` (an (N, 3) array), ``.ply`` (its
    vertices) or ``.xyz``/``.txt``/``.csv`` (whitespace- or comma-separated columns x y z [...])."""
    path = _existing(path)
    ext = path.suffix.lower()
    try:
        if ext == ".npy":
            points = load_npy(path, InvalidTerrain, "point-cloud .npy")
        elif ext == ".ply":
            geom = trimesh.load(path, process=False)
            points = np.asarray(getattr(geom, "vertices", np.zeros((0, 3))))
        elif ext in (".xyz", ".txt", ".csv"):
            points = np.loadtxt(path, delimiter="," if ext == ".csv" else None, ndmin=2)
        else:
            raise InvalidTerrain(
                f"{path}: unknown point-cloud format {ext!r}; valid formats: "
                + ", ".join(POINT_FORMATS)
            )
    except InvalidTerrain:
        raise
    except Exception as exc:
        raise InvalidTerrain(f"{path}: could not be read as a point cloud: {exc}") from exc
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise InvalidTerrain(f"{path}: points must have shape (N, 3), got {points.shape}")
    if not (np.issubdtype(points.dtype, np.integer) or np.issubdtype(points.dtype, np.floating)):
        raise InvalidTerrain(f"{path}: points have dtype {points.dtype}, expected real numbers")
    points = np.asarray(points[:, :3], dtype=np.float64)
    if len(points) < MIN_POINTS:
        raise InvalidTerrain(f"{path}: {len(points)} points; a cloud needs at least {MIN_POINTS}")
    if not np.isfinite(points).all():
        row = int(np.argwhere(~np.isfinite(points))[0][0])
        raise InvalidTerrain(f"{path}: points hold NaN or inf (first at row {row})")
    if np.abs(points).max() > MAX_COORD_M:
        raise InvalidTerrain(
            f"{path}: coordinates up to {np.abs(points).max():.3g} m; terrains are in metres, "
            f"within {MAX_COORD_M:g} m of the origin"
        )
    return points
