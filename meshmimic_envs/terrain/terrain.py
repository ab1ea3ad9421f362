"""The terrain: solid planar primitives (boxes, convex or closed meshes), their faces and an
optional ground.

A :class:`Terrain` is what every stage downstream of reconstruction reads: its exact signed distance
(:meth:`Terrain.sdf`), heights (:func:`~meshmimic_envs.terrain.heights.sample_heights`), surface
samples, a watertight union mesh and the MuJoCo pieces
(:func:`~meshmimic_envs.terrain.mjcf.compose_scene`).

On disk a terrain is a folder with ``terrain.obj`` (the watertight union of the solids, for viewing
and collision) and ``primitives.json`` (schema version, name, ground flag, boxes, planar polygons,
extra meshes as vertex/face lists, metadata), which :meth:`Terrain.load` reads back exactly.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh

from meshmimic_envs.atomic import write_text_atomic
from meshmimic_envs.errors import InvalidTerrain, NameNotFound
from meshmimic_envs.terrain.heights import sample_heights
from meshmimic_envs.terrain.primitives import (
    Box,
    PlanarPolygon,
    box_from_mesh,
    derived_planes,
    mesh_planes,
)
from meshmimic_envs.terrain.readers import load_mesh_file, repaired_solid
from meshmimic_envs.terrain.sdf import MeshSolid, boxes_sdf, ground_sdf, mesh_sdf

__all__ = [
    "GROUND_MARGIN",
    "JSON_NAME",
    "OBJ_NAME",
    "SCHEMA_VERSION",
    "Terrain",
    "derived_planes",
    "mesh_planes",
]

SCHEMA_VERSION = 1
OBJ_NAME = "terrain.obj"
JSON_NAME = "primitives.json"
GROUND_MARGIN = 1.0
"""Margin (m) around the solids' footprint that counts as the area of interest of the ground."""
_EXPOSED_EPS = 1e-4  # m: a surface sample is exposed if the point this far along its normal is free


@dataclass(frozen=True, eq=False)
class Terrain:
    """A scene's static geometry, world frame z up, metres.

    Solids are ``boxes`` (yaw-only oriented boxes) and ``meshes`` (other closed solids: ramps,
    tilted boxes, arbitrary watertight meshes); the ground is the half-space z <= 0 when ``ground``.
    ``planes`` are the planar polygons of the solids' faces (derived from the solids when not given,
    e.g. fitted ones are kept as given).
    """

    name: str
    """Terrain id (a scene name, or a file stem)."""
    boxes: tuple[Box, ...] = ()
    """Solid oriented boxes."""
    planes: tuple[PlanarPolygon, ...] = ()
    """Planar polygon primitives (face planes with boundaries); derived from the solids when
    empty."""
    ground: bool = True
    """Whether an infinite ground plane z = 0 (solid below) is part of the terrain."""
    meshes: tuple[trimesh.Trimesh, ...] = ()
    """Extra watertight solids that are not boxes (outward normals), m."""
    metadata: dict = field(default_factory=dict)
    """Free-form provenance (source files and their sha256, fit settings, ...);
    JSON-serialisable."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", str(self.name))
        boxes = tuple(self.boxes)
        for i, box in enumerate(boxes):
            if not isinstance(box, Box):
                raise InvalidTerrain(
                    f"Terrain {self.name!r}: boxes[{i}] is a {type(box).__name__}, not a Box"
                )
        meshes = []
        for i, mesh in enumerate(self.meshes):
            if not isinstance(mesh, trimesh.Trimesh):
                raise InvalidTerrain(f"Terrain {self.name!r}: meshes[{i}] is not a trimesh.Trimesh")
            if not mesh.is_watertight or mesh.volume <= 0:
                mesh = repaired_solid(mesh, f"Terrain {self.name!r} meshes[{i}]")
            meshes.append(mesh)
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "meshes", tuple(meshes))
        object.__setattr__(self, "ground", bool(self.ground))
        object.__setattr__(self, "metadata", dict(self.metadata))
        object.__setattr__(self, "_mesh_solids", tuple(MeshSolid.from_mesh(m) for m in self.meshes))
        if not self.planes:
            object.__setattr__(
                self, "planes", derived_planes(boxes, self.meshes, ground=self.ground)
            )
        else:
            object.__setattr__(self, "planes", tuple(self.planes))

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_boxes(
        cls,
        boxes: Iterable[Box],
        name: str = "boxes",
        ground: bool = True,
        meshes: Iterable[trimesh.Trimesh] = (),
        metadata: dict | None = None,
    ) -> Terrain:
        """A terrain made of ``boxes`` (and optional extra solids ``meshes``)."""
        return cls(
            name=name,
            boxes=tuple(boxes),
            ground=ground,
            meshes=tuple(meshes),
            metadata=dict(metadata or {}),
        )

    @classmethod
    def flat(cls, name: str = "flat") -> Terrain:
        """Just the ground plane z = 0."""
        return cls(name=name, ground=True)

    @classmethod
    def from_mesh_files(
        cls,
        paths: str | Path | Sequence[str | Path],
        name: str | None = None,
        ground: bool = True,
        box_tol: float = 2e-3,
    ) -> Terrain:
        """A terrain from mesh files (OBJ/STL/PLY, m, z up).

        Each file is split into connected components; each component is repaired if needed (or
        refused when it stays open), recognised as a :class:`Box` when it is one rotated only about
        z (within ``box_tol`` m, see :func:`~meshmimic_envs.terrain.primitives.box_from_mesh`), and
        kept as a mesh solid otherwise. With ``ground``, slabs lying wholly below z = 0 (such as a
        ground box) are redundant and dropped.

        Raises:
            InvalidTerrain: no files, a missing file, an unknown format, or an open mesh that cannot
            be closed.
        """
        paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
        if not paths:
            raise InvalidTerrain("Terrain.from_mesh_files: no mesh files given")
        boxes, meshes, sources, dropped = [], [], [], []
        for path in map(Path, paths):
            mesh = load_mesh_file(path)
            sources.append(
                {"file": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
            )
            parts = mesh.split(only_watertight=False) if mesh.body_count > 1 else [mesh]
            for j, part in enumerate(parts):
                where = f"{path}" + (f" (component {j})" if len(parts) > 1 else "")
                solid = repaired_solid(part, where)
                if ground and solid.bounds[1, 2] <= 1e-6:
                    dropped.append(where)
                    continue
                box = box_from_mesh(solid, tol=box_tol)
                if box is not None:
                    boxes.append(box)
                else:
                    meshes.append(solid)
        metadata = {"source": "mesh files", "files": sources}
        if dropped:
            metadata["dropped_below_ground"] = dropped
        if name is None:
            first = Path(paths[0]).resolve()
            name = first.parent.parent.name if first.parent.name == "box_models" else first.stem
        return cls(
            name=name, boxes=tuple(boxes), ground=ground, meshes=tuple(meshes), metadata=metadata
        )

    # ------------------------------------------------------------------ queries

    def sdf(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (N,) in m and its unit gradient (N, 3) at world points (N, 3).

        Negative inside any solid or below the ground; exact for every primitive; the union is the
        minimum (see :mod:`meshmimic_envs.terrain.sdf`). A terrain with no solids and no ground
        gives ``+inf``.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1 and p.shape == (3,):
            p = p[None]
        if p.ndim != 2 or p.shape[1] != 3:
            raise InvalidTerrain(f"Terrain.sdf: points must have shape (N, 3), got {p.shape}")
        dist, grad = boxes_sdf(p, self.boxes)
        parts = [ground_sdf(p)] if self.ground else []
        parts += [mesh_sdf(p, s) for s in self._mesh_solids]
        for d, g in parts:
            closer = d < dist
            dist = np.where(closer, d, dist)
            grad[closer] = g[closer]
        return dist, grad

    def top_height(self, points_xy: np.ndarray) -> np.ndarray:
        """Alias of :func:`~meshmimic_envs.terrain.heights.sample_heights` (N,) m."""
        return sample_heights(self, points_xy)

    def solid_meshes(self) -> list[trimesh.Trimesh]:
        """Every solid as its own closed mesh: the boxes first, then ``meshes``."""
        return [b.to_mesh() for b in self.boxes] + [m.copy() for m in self.meshes]

    def mesh(self) -> trimesh.Trimesh:
        """Watertight union of the solids (manifold3d boolean union), without the infinite
        ground."""
        solids = self.solid_meshes()
        if not solids:
            return trimesh.Trimesh()
        if len(solids) == 1:
            return solids[0]
        try:
            out = trimesh.boolean.union(solids, engine="manifold")
        except Exception as exc:  # noqa: BLE001 - fall back to the (still closed) disjoint concatenation
            out = trimesh.util.concatenate(solids)
            out.metadata["union_error"] = str(exc)
        return out

    def bounds(self) -> np.ndarray:
        """Axis-aligned bounds (2, 3) of the solids, m; the ground's area of interest when there are
        none."""
        solids = [b.corners() for b in self.boxes] + [np.asarray(m.vertices) for m in self.meshes]
        if not solids:
            m = GROUND_MARGIN
            return np.array([[-m, -m, 0.0], [m, m, 0.0]])
        pts = np.concatenate(solids)
        return np.stack([pts.min(axis=0), pts.max(axis=0)])

    def ground_area(self, margin: float = GROUND_MARGIN) -> np.ndarray:
        """The ground's area of interest (2, 2) [[xmin, ymin], [xmax, ymax]]: solids' footprint +
        margin, m."""
        b = self.bounds()[:, :2].copy()
        b[0] -= margin
        b[1] += margin
        return b

    def surface_points(
        self,
        n: int,
        rng: np.random.Generator | int | None = None,
        *,
        ground: bool | None = None,
        margin: float = GROUND_MARGIN,
        return_normals: bool = False,
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """``n`` points (n, 3) uniformly distributed over the exposed surface of the terrain, m.

        Exposed: on a solid's face (or the ground inside :meth:`ground_area`) and not covered by
        another solid or buried in the ground (the point 0.1 mm along the outward normal is outside
        every solid). With ``return_normals`` also returns the outward unit normals (n, 3).
        """
        rng = np.random.default_rng(rng)
        use_ground = self.ground if ground is None else bool(ground)
        solids = self.solid_meshes()
        areas = [float(m.area) for m in solids]
        area_box = self.ground_area(margin)
        if use_ground:
            areas.append(float(np.prod(area_box[1] - area_box[0])))
        if n <= 0:
            empty = np.zeros((0, 3))
            return (empty, empty) if return_normals else empty
        if not areas or sum(areas) <= 0:
            raise InvalidTerrain(f"Terrain {self.name!r}: has no surface to sample")
        weights = np.asarray(areas) / sum(areas)
        got_p, got_n, total = [], [], 0
        for _ in range(50):
            counts = rng.multinomial(2 * n + 64, weights)
            for k, count in enumerate(counts):
                if count == 0:
                    continue
                if k < len(solids):
                    pts, face = trimesh.sample.sample_surface(
                        solids[k], int(count), seed=int(rng.integers(2**31))
                    )
                    nrm = solids[k].face_normals[face]
                else:
                    xy = rng.uniform(area_box[0], area_box[1], size=(int(count), 2))
                    pts = np.c_[xy, np.zeros(len(xy))]
                    nrm = np.tile([0.0, 0.0, 1.0], (len(xy), 1))
                free, _ = self.sdf(pts + _EXPOSED_EPS * nrm)
                keep = free > 0.5 * _EXPOSED_EPS
                got_p.append(pts[keep])
                got_n.append(nrm[keep])
                total += int(keep.sum())
            if total >= n:
                break
        pts, nrm = np.concatenate(got_p), np.concatenate(got_n)
        if len(pts) < n:
            raise InvalidTerrain(
                f"Terrain {self.name!r}: its exposed surface is too small to sample"
            )
        pick = rng.permutation(len(pts))[:n]
        return (pts[pick], nrm[pick]) if return_normals else pts[pick]

    # ------------------------------------------------------------------ augmentation

    def resized(
        self,
        box_index: int,
        height: float | None = None,
        scale: float | Sequence[float] | None = None,
    ) -> Terrain:
        """A copy with box ``box_index`` changed: ``height`` sets its top (m, the bottom stays where
        it is); ``scale`` multiplies its half extents (a float or 3 floats; the bottom face stays in
        place)."""
        if not 0 <= box_index < len(self.boxes):
            raise NameNotFound(
                "box index", box_index, range(len(self.boxes)), f"terrain {self.name!r}"
            )
        box = self.boxes[box_index]
        hx, hy, hz = box.half_extents
        bottom = box.bottom_height
        if scale is not None:
            s = np.broadcast_to(np.asarray(scale, float), (3,))
            if not np.all(np.isfinite(s)) or np.any(s <= 0):
                raise InvalidTerrain(f"Terrain.resized: scale must be > 0, got {scale}")
            hx, hy, hz = hx * s[0], hy * s[1], hz * s[2]
        if height is not None:
            if not math.isfinite(height) or height <= bottom:
                raise InvalidTerrain(
                    f"Terrain.resized: height {height} m must be above the box bottom "
                    f"{bottom:.4f} m"
                )
            hz = (height - bottom) / 2
        new = Box(
            center=(box.center[0], box.center[1], bottom + hz),
            half_extents=(hx, hy, hz),
            yaw=box.yaw,
        )
        boxes = self.boxes[:box_index] + (new,) + self.boxes[box_index + 1 :]
        meta = dict(self.metadata)
        meta.setdefault("augmentations", [])
        meta["augmentations"] = list(meta["augmentations"]) + [
            {
                "box_index": box_index,
                "height": height,
                "scale": None if scale is None else np.ravel(scale).tolist(),
            }
        ]
        return replace(self, boxes=boxes, planes=(), metadata=meta)

    def scaled(self, factor: float, metadata_key: str = "scaled_by") -> Terrain:
        """A copy with every solid scaled by ``factor`` about the world origin (the ground z = 0
        stays); the planes are derived again and ``metadata[metadata_key]`` records the factor."""
        if not (math.isfinite(factor) and factor > 0):
            raise InvalidTerrain(f"Terrain.scaled: factor must be > 0, got {factor}")
        boxes = tuple(
            Box(
                center=tuple(factor * np.asarray(b.center)),
                half_extents=tuple(factor * np.asarray(b.half_extents)),
                yaw=b.yaw,
            )
            for b in self.boxes
        )
        meshes = []
        for m in self.meshes:
            m = m.copy()
            m.apply_scale(factor)
            meshes.append(m)
        return replace(
            self,
            boxes=boxes,
            meshes=tuple(meshes),
            planes=(),
            metadata={**self.metadata, metadata_key: factor},
        )

    # ------------------------------------------------------------------ files

    def to_dict(self) -> dict:
        return {
            "schema_version": SCHEMA_VERSION,
            "name": self.name,
            "ground": self.ground,
            "boxes": [b.to_dict() for b in self.boxes],
            "planes": [p.to_dict() for p in self.planes],
            "meshes": [
                {"vertices": np.asarray(m.vertices).tolist(), "faces": np.asarray(m.faces).tolist()}
                for m in self.meshes
            ],
            "metadata": self.metadata,
        }

    @classmethod
    def from_dict(cls, data: dict, where: str = JSON_NAME) -> Terrain:
        if not isinstance(data, dict):
            raise InvalidTerrain(f"{where}: expected a JSON object")
        version = data.get("schema_version")
        if version != SCHEMA_VERSION:
            raise InvalidTerrain(
                f"{where}: schema_version {version!r} is not the supported {SCHEMA_VERSION}"
            )
        for key in ("name", "boxes"):
            if key not in data:
                raise InvalidTerrain(f"{where}: missing field {key!r}")
        boxes = tuple(Box.from_dict(b, f"{where} boxes[{i}]") for i, b in enumerate(data["boxes"]))
        planes = tuple(
            PlanarPolygon.from_dict(p, f"{where} planes[{i}]")
            for i, p in enumerate(data.get("planes", []))
        )
        meshes = []
        for i, m in enumerate(data.get("meshes", [])):
            try:
                mesh = trimesh.Trimesh(
                    np.asarray(m["vertices"], float), np.asarray(m["faces"], int), process=False
                )
            except (KeyError, TypeError, ValueError) as exc:
                raise InvalidTerrain(
                    f"{where} meshes[{i}]: needs vertices (V, 3) and faces (F, 3): {exc}"
                ) from exc
            meshes.append(repaired_solid(mesh, f"{where} meshes[{i}]"))
        return cls(
            name=data["name"],
            boxes=boxes,
            planes=planes,
            ground=bool(data.get("ground", True)),
            meshes=tuple(meshes),
            metadata=dict(data.get("metadata", {})),
        )

    def save(self, folder: str | Path) -> Path:
        """Write ``folder/terrain.obj`` and ``folder/primitives.json`` (each atomically); returns
        the folder."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        mesh = self.mesh()
        obj = (
            trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False)
            if len(mesh.faces)
            else "# empty terrain (ground only)\n"
        )
        _write_atomic(folder / OBJ_NAME, obj)
        _write_atomic(folder / JSON_NAME, json.dumps(self.to_dict(), indent=1))
        return folder

    @classmethod
    def load(cls, path: str | Path) -> Terrain:
        """Read a terrain: a folder holding ``primitives.json`` (and ``terrain.obj``), the JSON file
        itself, a ``terrain.obj`` with its ``primitives.json`` beside it, or any OBJ/STL/PLY mesh
        file (through :meth:`from_mesh_files`).

        Raises:
            InvalidTerrain: nothing there, malformed JSON or fields, or an unreadable mesh.
        """
        path = Path(path)
        if path.is_dir():
            json_path = path / JSON_NAME
            if not json_path.is_file():
                raise InvalidTerrain(f"{path}: folder has no {JSON_NAME}")
        elif path.suffix.lower() == ".json":
            json_path = path
        elif path.is_file() and (path.parent / JSON_NAME).is_file() and path.name == OBJ_NAME:
            json_path = path.parent / JSON_NAME
        else:
            return cls.from_mesh_files([path], name=path.stem)
        if not json_path.is_file():
            raise InvalidTerrain(f"{json_path}: no such file")
        try:
            data = json.loads(json_path.read_text())
        except (OSError, ValueError) as exc:  # ValueError: JSON and UTF-8 decoding
            raise InvalidTerrain(f"{json_path}: not valid JSON: {exc}") from exc
        return cls.from_dict(data, str(json_path))

    def summary(self) -> dict:
        """A JSON-serialisable overview (what ``meshmimic terrain info`` prints)."""
        mesh = self.mesh()
        return {
            "name": self.name,
            "ground": self.ground,
            "boxes": [dict(b.to_dict(), top_height=b.top_height) for b in self.boxes],
            "meshes": [
                {
                    "vertices": len(m.vertices),
                    "faces": len(m.faces),
                    "convex": bool(m.is_convex),
                    "volume_m3": float(m.volume),
                }
                for m in self.meshes
            ],
            "planes": len(self.planes),
            "bounds": self.bounds().tolist(),
            "union_mesh": {
                "vertices": len(mesh.vertices),
                "faces": len(mesh.faces),
                "watertight": bool(mesh.is_watertight) if len(mesh.faces) else None,
                "volume_m3": float(mesh.volume) if len(mesh.faces) else 0.0,
            },
            "metadata": self.metadata,
        }


def _write_atomic(path: Path, text: str) -> None:
    write_text_atomic(path, text)
