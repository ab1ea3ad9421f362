"""The G1's visual meshes decimated for drawing, cached on disk by content hash.

mjlab's G1 draws 393,000 triangles in 35 meshes (the torso alone 51,000, each rubber hand 45,000):
more than a software WebGL, the mesh conversion and the websocket want for a figure a few hundred
pixels tall. :func:`lite_g1_spec` gives the G1 with each mesh decimated by quadric edge collapse
(``fast-simplification``, through trimesh's ``simplify_quadric_decimation``) to its share of
:data:`LITE_BUDGET` triangles in all, proportional to its own count and at least
:data:`LITE_MIN_FACES`. Quadric decimation keeps a mesh's silhouette and its extent
(``tests/test_view.py`` checks the bounding boxes); the bodies' inertias stay the MJCF's own, so
the model's kinematics do not change.

The decimated meshes are written (atomically) as STL under
``<cache>/view/g1-lite-<key>/``, ``<cache>`` being ``$MESHMIMIC_CACHE`` or
``~/.cache/meshmimic`` and ``<key>`` a hash of the source meshes' bytes, the budget and the
decimator's version: a changed source mesh or budget builds a new folder, an unchanged one is read
back without decimating.
"""

from __future__ import annotations

import hashlib
import json
from importlib.metadata import version
from pathlib import Path

import mujoco

from meshmimic_envs.assets import cache_dir
from meshmimic_envs.atomic import atomic_path
from meshmimic_envs.robots.g1 import g1_spec

LITE_BUDGET = 24_000
"""Triangles for the G1's 35 visual meshes together (mjlab's hold 393,270)."""
LITE_MIN_FACES = 400
"""A mesh keeps at least this many triangles (or all it has)."""
LITE_VERSION = 2
"""Bumped when the decimation changes in a way the key does not see."""


def lite_faces(faces: dict[str, int], budget: int = LITE_BUDGET) -> dict[str, int]:
    """Each mesh's target triangle count: its share of ``budget`` by its own count, at least
    :data:`LITE_MIN_FACES`, never more than it has."""
    total = sum(faces.values())
    scale = min(1.0, budget / max(total, 1))
    return {k: min(n, max(LITE_MIN_FACES, round(n * scale))) for k, n in faces.items()}


def _source_key(files: list[Path], budget: int) -> str:
    h = hashlib.sha256()  # the decimator's version from its metadata: importing it takes 0.15 s
    params = [LITE_VERSION, budget, LITE_MIN_FACES, version("fast-simplification")]
    h.update(json.dumps(params).encode())
    for path in files:
        h.update(path.name.encode())
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()[:16]


def _sources(spec: mujoco.MjSpec) -> list[Path]:
    src = Path(spec.modelfiledir) / spec.meshdir
    return [src / mesh.file for mesh in spec.meshes]


def lite_key(spec: mujoco.MjSpec, budget: int = LITE_BUDGET) -> str:
    """The key of the G1 ``spec``'s decimated meshes for ``budget`` (see the module)."""
    return _source_key(_sources(spec), budget)


def lite_mesh_folder(spec: mujoco.MjSpec, budget: int = LITE_BUDGET) -> tuple[Path, list[Path]]:
    """``(folder, sources)``: where the decimated meshes of the G1 ``spec`` for ``budget`` live
    (built when missing) and the source mesh files, in the spec's order."""
    sources = _sources(spec)
    out = cache_dir() / "view" / f"g1-lite-{_source_key(sources, budget)}"
    done = out / "faces.json"
    if done.is_file():
        return out, sources
    import trimesh  # only to decimate (1 s of imports)

    meshes = {p.stem: trimesh.load(p, force="mesh") for p in sources}
    targets = lite_faces({k: len(m.faces) for k, m in meshes.items()}, budget)
    kept = {}
    for name, tm in meshes.items():
        if len(tm.faces) > targets[name]:
            tm = tm.simplify_quadric_decimation(face_count=targets[name])
        kept[name] = len(tm.faces)
        with atomic_path(out / f"{name}.stl") as tmp:
            tm.export(tmp, file_type="stl")
    with atomic_path(done) as tmp:  # written last: the folder is complete
        Path(tmp).write_text(json.dumps(kept, indent=1) + "\n")
    return out, sources


def lite_g1_spec(budget: int = LITE_BUDGET) -> mujoco.MjSpec:
    """The G1 with its visual meshes decimated to :data:`LITE_BUDGET` triangles in all (see the
    module's docstring), read from the cache."""

    spec = g1_spec()
    folder, _ = lite_mesh_folder(spec, budget)
    for mesh in spec.meshes:
        mesh.file = str(folder / (Path(mesh.file).stem + ".stl"))
    return spec
