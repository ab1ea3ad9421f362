"""What the viewer sends of a model's geometry, without importing mjviser or trimesh (so that
:mod:`.first` can draw a cached first frame before the world is built): the
:class:`ScenePayload` of GLB meshes, cached under ``<cache>/view/scene-<key>.npz``, and the
floor grid as mjviser draws it. :mod:`.scene` builds a payload and draws it with mjviser."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path

import mujoco
import numpy as np

from meshmimic_envs.assets import cache_dir
from meshmimic_envs.atomic import atomic_path

PAYLOAD_VERSION = 1
"""Bumped when the payload's layout or its conversion changes."""
DRAWN_GROUPS = 3
"""Geom groups 0-2 are drawn (mjviser's default visible groups); 3-5 are not sent."""


@dataclass(kw_only=True, eq=False)
class MeshGroup:
    """One batched (moving) or fixed mesh: ``glb`` bytes in body space, its vertices and faces
    (for the ghost, drawn from the same geometry)."""

    name: str
    body_ids: list[int]
    group_id: int
    mocap: bool = False
    glb: bytes = b""
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int32))


@dataclass(kw_only=True, eq=False)
class ScenePayload:
    """What the viewer sends of a model's geometry: batched body groups and fixed groups."""

    key: str
    bodies: list[MeshGroup]
    fixed: list[MeshGroup]
    from_cache: bool = False

    def save(self, path: Path) -> None:

        arrays, manifest = {}, {"key": self.key, "bodies": [], "fixed": []}
        for kind in ("bodies", "fixed"):
            for j, g in enumerate(getattr(self, kind)):
                tag = f"{kind}_{j}"
                arrays[f"{tag}_glb"] = np.frombuffer(g.glb, dtype=np.uint8)
                arrays[f"{tag}_v"] = g.vertices.astype(np.float32)
                arrays[f"{tag}_f"] = g.faces.astype(np.int32)
                entry = {"name": g.name, "body_ids": g.body_ids, "group_id": g.group_id}
                manifest[kind].append({**entry, "mocap": g.mocap})
        arrays["manifest"] = np.frombuffer(json.dumps(manifest).encode(), dtype=np.uint8)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)

    @classmethod
    def load(cls, path: Path) -> ScenePayload:
        with np.load(path, allow_pickle=False) as z:
            manifest = json.loads(z["manifest"].tobytes())
            groups = {}
            for kind in ("bodies", "fixed"):
                groups[kind] = [
                    MeshGroup(
                        **entry,
                        glb=z[f"{kind}_{j}_glb"].tobytes(),
                        vertices=z[f"{kind}_{j}_v"],
                        faces=z[f"{kind}_{j}_f"],
                    )
                    for j, entry in enumerate(manifest[kind])
                ]
        return cls(key=manifest["key"], from_cache=True, **groups)


def payload_key(model: mujoco.MjModel) -> str:
    """sha256 of the compiled model (``mj_saveModel``'s bytes) and the converters' versions."""
    buf = np.empty(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    h = hashlib.sha256(buf.tobytes())
    versions = [PAYLOAD_VERSION, *(version(p) for p in ("mjviser", "viser", "trimesh"))]
    h.update(json.dumps(versions).encode())
    return h.hexdigest()[:24]


def payload_path(key: str) -> Path:

    return cache_dir() / "view" / f"scene-{key}.npz"


def add_floor_grid(scene, name: str, *, position, wxyz):
    """A world plane as the viewer draws it: an infinite grid fading at 50 m."""
    return scene.add_grid(
        name,
        infinite_grid=True,
        fade_distance=50.0,
        shadow_opacity=0.2,
        plane_opacity=0.4,
        position=position,
        wxyz=wxyz,
    )
