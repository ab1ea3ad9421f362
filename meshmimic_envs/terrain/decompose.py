"""Convex decomposition of terrain solids for MuJoCo collision (coacd), cached by mesh hash.

MuJoCo collides mesh geoms through their convex hulls, so a non-convex solid must be split into
convex pieces. The mesh is first split into connected components; a component that already is convex
(its volume equals its hull's within ``convex_tol``) is kept as it is, and only the others go
through coacd (Wei et al., "Approximate Convex Decomposition for 3D Meshes with Collision-Aware
Concavity and Tree Search", SIGGRAPH 2022). This is both exact for boxes and slabs and much faster
than coacd on the whole scene (see PEERS.md: 15 s and 7-8 pieces for a 3-box scene, against one
exact piece per box in 0.05-0.08 s).

Results are cached as ``.npz`` files under ``cache_dir`` keyed by the sha256 of the component's
vertices, faces and the coacd settings.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from meshmimic_envs.assets import cache_dir
from meshmimic_envs.errors import InvalidTerrain

COACD_THRESHOLD = 0.05
"""coacd concavity threshold (its ``threshold``; dimensionless, relative to the bounding box
diagonal)."""


def default_cache_dir() -> Path:
    """``<meshmimic cache>/coacd``."""

    return cache_dir() / "coacd"


def mesh_hash(mesh: trimesh.Trimesh, salt: str = "") -> str:
    """sha256 of a mesh's float64 vertices and int64 faces (and ``salt``)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(salt.encode())
    return h.hexdigest()


def is_convex_solid(mesh: trimesh.Trimesh, convex_tol: float = 1e-6) -> bool:
    """Whether a closed mesh is convex: ``|V_hull - V| <= convex_tol * V_hull``."""
    hull_volume = float(mesh.convex_hull.volume)
    return hull_volume > 0 and abs(hull_volume - float(mesh.volume)) <= convex_tol * hull_volume


def _coacd(mesh: trimesh.Trimesh, threshold: float) -> list[trimesh.Trimesh]:
    try:
        import coacd
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise InvalidTerrain("decompose_convex needs coacd: pip install coacd") from exc
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), threshold=threshold, seed=0
    )
    return [trimesh.Trimesh(np.asarray(v), np.asarray(f)) for v, f in parts]


def decompose_convex(
    mesh: trimesh.Trimesh,
    cache_dir: str | Path | None = None,
    *,
    threshold: float = COACD_THRESHOLD,
    convex_tol: float = 1e-6,
) -> list[trimesh.Trimesh]:
    """Convex pieces (a list of closed convex meshes, m) whose union approximates ``mesh``.

    Connected components that are convex are returned unchanged; the others are decomposed by coacd
    with ``threshold``, cached in ``cache_dir`` (default :func:`default_cache_dir`) by
    :func:`mesh_hash`.

    Raises:
        InvalidTerrain: the mesh has no faces or non-finite vertices.
    """
    if len(mesh.faces) == 0 or not np.isfinite(mesh.vertices).all():
        raise InvalidTerrain("decompose_convex: the mesh is empty or has non-finite vertices")
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    components = mesh.split(only_watertight=False) if mesh.body_count > 1 else [mesh]
    pieces: list[trimesh.Trimesh] = []
    for part in components:
        if part.is_watertight and is_convex_solid(part, convex_tol):
            pieces.append(part)
            continue
        key = mesh_hash(part, salt=f"coacd threshold={threshold}")
        path = cache / f"{key}.npz"
        if path.is_file():
            with np.load(path) as data:
                count = int(data["count"])
                pieces.extend(trimesh.Trimesh(data[f"v{i}"], data[f"f{i}"]) for i in range(count))
            continue
        got = _coacd(part, threshold)
        cache.mkdir(parents=True, exist_ok=True)
        arrays = {"count": np.array(len(got))}
        for i, piece in enumerate(got):
            arrays[f"v{i}"], arrays[f"f{i}"] = np.asarray(piece.vertices), np.asarray(piece.faces)
        fd, tmp = tempfile.mkstemp(dir=cache, suffix=".npz")
        os.close(fd)
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
        pieces.extend(got)
    return pieces
