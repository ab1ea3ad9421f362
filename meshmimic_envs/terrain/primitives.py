"""Planar terrain primitives: oriented boxes (yaw about z), planar polygons, and the planar faces of
solids (:func:`mesh_planes`, :func:`derived_planes`).

A :class:`Box` is the solid primitive that climbing scenes, platforms and steps are made of: a
centre, half extents along its own axes and a rotation ``yaw`` (rad) about the world z axis, all in
metres. A :class:`PlanarPolygon` is a planar face ``{x : normal . x = offset}`` bounded by a convex
or simple polygon (its vertices in order, counter-clockwise seen from the side the normal points
to).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from meshmimic_envs.errors import InvalidTerrain

# Corner signs in the order trimesh.creation.box uses, so that faces index into them.
_CORNER_SIGNS = np.array(
    [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float
)
# The six faces of a box as (axis, sign) and their four corner indices, counter-clockwise from
# outside.
_FACE_CORNERS = {
    (0, -1): (0, 1, 3, 2),
    (0, 1): (4, 6, 7, 5),
    (1, -1): (0, 4, 5, 1),
    (1, 1): (2, 3, 7, 6),
    (2, -1): (0, 2, 6, 4),
    (2, 1): (1, 5, 7, 3),
}


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation (3, 3) about world z by ``yaw`` rad (columns are the box axes in the world
    frame)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, kw_only=True)
class Box:
    """A solid oriented box: world point ``x`` is inside iff ``|R(yaw)^T (x - center)| <=
    half_extents``."""

    center: tuple[float, float, float]
    """Centre in the world frame, m."""
    half_extents: tuple[float, float, float]
    """Half sizes along the box's own x, y, z axes, m (all > 0)."""
    yaw: float = 0.0
    """Rotation about the world z axis, rad."""

    def __post_init__(self) -> None:
        center = tuple(float(v) for v in np.asarray(self.center, float).reshape(-1))
        half = tuple(float(v) for v in np.asarray(self.half_extents, float).reshape(-1))
        if len(center) != 3 or len(half) != 3:
            raise InvalidTerrain(
                f"Box: center and half_extents need 3 values, got {center}, {half}"
            )
        if not all(map(math.isfinite, center + half + (float(self.yaw),))):
            raise InvalidTerrain(
                f"Box: non-finite center/half_extents/yaw {center}, {half}, {self.yaw}"
            )
        if min(half) <= 0.0:
            raise InvalidTerrain(f"Box: half_extents must be > 0 m, got {half}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "half_extents", half)
        object.__setattr__(self, "yaw", float(self.yaw))

    @property
    def rotation(self) -> np.ndarray:
        """World-from-box rotation (3, 3)."""
        return yaw_matrix(self.yaw)

    @property
    def top_height(self) -> float:
        """z of the top face, m."""
        return self.center[2] + self.half_extents[2]

    @property
    def bottom_height(self) -> float:
        """z of the bottom face, m."""
        return self.center[2] - self.half_extents[2]

    @property
    def volume(self) -> float:
        """Volume, m^3."""
        hx, hy, hz = self.half_extents
        return 8.0 * hx * hy * hz

    @property
    def quat(self) -> tuple[float, float, float, float]:
        """Orientation as a unit quaternion, wxyz (rotation by ``yaw`` about z)."""
        return (math.cos(self.yaw / 2), 0.0, 0.0, math.sin(self.yaw / 2))

    def corners(self) -> np.ndarray:
        """The 8 corners in the world frame (8, 3), m."""
        return _CORNER_SIGNS * np.asarray(self.half_extents) @ self.rotation.T + np.asarray(
            self.center
        )

    def footprint(self) -> np.ndarray:
        """The xy rectangle (4, 2) covered by the box, counter-clockwise, m."""
        hx, hy, _ = self.half_extents
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return local @ self.rotation[:2, :2].T + np.asarray(self.center[:2])

    def to_mesh(self) -> trimesh.Trimesh:
        """A closed 12-triangle mesh of the box (outward normals)."""
        transform = np.eye(4)
        transform[:3, :3] = self.rotation
        transform[:3, 3] = self.center
        return trimesh.creation.box(
            extents=2.0 * np.asarray(self.half_extents), transform=transform
        )

    def faces(self) -> tuple[PlanarPolygon, ...]:
        """The six faces as planar polygons (outward normals)."""
        corners, rot = self.corners(), self.rotation
        out = []
        for (axis, sign), idx in _FACE_CORNERS.items():
            normal = sign * rot[:, axis]
            verts = corners[list(idx)]
            out.append(
                PlanarPolygon(normal=normal, offset=float(normal @ verts[0]), vertices=verts)
            )
        return tuple(out)

    def to_dict(self) -> dict:
        return {
            "center": list(self.center),
            "half_extents": list(self.half_extents),
            "yaw": self.yaw,
        }

    @classmethod
    def from_dict(cls, data: dict, where: str = "box") -> Box:
        try:
            return cls(
                center=data["center"], half_extents=data["half_extents"], yaw=data.get("yaw", 0.0)
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidTerrain(
                f"{where}: needs center, half_extents (3 floats each) and yaw: {exc}"
            ) from exc


@dataclass(frozen=True, kw_only=True, eq=False)
class PlanarPolygon:
    """A planar face ``normal . x = offset`` bounded by ``vertices`` (K, 3), in order, m."""

    normal: np.ndarray
    """Unit normal (3,), pointing out of the solid (or up, for a ground patch)."""
    offset: float
    """Plane offset ``d`` in ``normal . x = d``, m."""
    vertices: np.ndarray
    """Boundary polygon (K, 3), K >= 3, ordered counter-clockwise seen from the normal's side, m."""

    def __post_init__(self) -> None:
        normal = np.asarray(self.normal, float).reshape(3)
        verts = np.asarray(self.vertices, float)
        norm = float(np.linalg.norm(normal))
        if not np.isfinite(norm) or norm < 1e-9:
            raise InvalidTerrain(f"PlanarPolygon: normal {normal} is zero or non-finite")
        if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) < 3 or not np.isfinite(verts).all():
            raise InvalidTerrain(
                f"PlanarPolygon: vertices must be finite (K>=3, 3), got {verts.shape}"
            )
        object.__setattr__(self, "normal", normal / norm)
        object.__setattr__(self, "offset", float(self.offset) / norm)
        object.__setattr__(self, "vertices", verts)

    @property
    def area(self) -> float:
        """Polygon area, m^2 (vector area projected on the normal)."""
        v = self.vertices
        cross = np.cross(v, np.roll(v, -1, axis=0)).sum(axis=0)
        return float(abs(0.5 * cross @ self.normal))

    def to_dict(self) -> dict:
        return {
            "normal": self.normal.tolist(),
            "offset": self.offset,
            "vertices": self.vertices.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict, where: str = "plane") -> PlanarPolygon:
        try:
            return cls(normal=data["normal"], offset=data["offset"], vertices=data["vertices"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidTerrain(f"{where}: needs normal, offset, vertices: {exc}") from exc


def box_from_mesh(mesh: trimesh.Trimesh, tol: float = 2e-3) -> Box | None:
    """Recognise a mesh as a :class:`Box` rotated only about z, or ``None`` if it is not one.

    Method: the minimum-area rectangle of the vertices' xy projection and their z range define a
    candidate box; the mesh is that box if every vertex lies within ``tol`` (m) of one of the
    candidate's corners and every candidate corner has a vertex within ``tol`` (so tilted boxes,
    wedges and other solids are rejected).
    """
    verts = np.unique(np.round(np.asarray(mesh.vertices, float), 9), axis=0)
    if len(verts) < 8 or not np.isfinite(verts).all():
        return None
    transform, rect = trimesh.bounds.oriented_bounds_2D(verts[:, :2])
    # transform maps world xy to the rectangle's centred frame: x_local = A x + b.
    rot2 = transform[:2, :2]
    center_xy = -rot2.T @ transform[:2, 2]
    yaw = math.atan2(rot2[0, 1], rot2[0, 0])  # row 0 of the transform is the rectangle's x axis
    zmin, zmax = verts[:, 2].min(), verts[:, 2].max()
    half = (rect[0] / 2, rect[1] / 2, (zmax - zmin) / 2)
    if min(half) <= tol:
        return None
    box = Box(center=(center_xy[0], center_xy[1], (zmin + zmax) / 2), half_extents=half, yaw=yaw)
    corners = box.corners()
    dist = np.linalg.norm(verts[:, None, :] - corners[None, :, :], axis=-1)
    if dist.min(axis=1).max() > tol or dist.min(axis=0).max() > tol:
        return None
    return _canonical(box)


def _canonical(box: Box) -> Box:
    """The same box with yaw in (-pi/4, pi/4] and the half extents swapped to match."""
    hx, hy, hz = box.half_extents
    yaw = box.yaw
    while yaw > math.pi / 4 + 1e-12:
        yaw -= math.pi / 2
        hx, hy = hy, hx
    while yaw <= -math.pi / 4 + 1e-12:
        yaw += math.pi / 2
        hx, hy = hy, hx
    return Box(center=box.center, half_extents=(hx, hy, hz), yaw=yaw)


def matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,), wxyz, of a rotation matrix (3, 3)."""
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot, dtype=np.float64).reshape(9))
    return quat


def oriented_box(
    mesh: trimesh.Trimesh, rel_tol: float = 1e-6
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(center (3,), half_extents (3,), rotation (3, 3))`` if a closed mesh is a box in any
    orientation (8 distinct vertices and the volume of its minimum oriented bounding box), else
    ``None``."""
    if len(np.unique(np.round(mesh.vertices, 9), axis=0)) != 8 or not mesh.is_watertight:
        return None
    obb = mesh.bounding_box_oriented
    if abs(float(obb.volume) - abs(float(mesh.volume))) > rel_tol * float(obb.volume) + 1e-12:
        return None
    transform = np.asarray(obb.primitive.transform)
    rot = transform[:3, :3].copy()
    if np.linalg.det(rot) < 0:
        rot[:, 2] *= -1.0
    return transform[:3, 3].copy(), np.asarray(obb.primitive.extents) / 2, rot


# ----------------------------------------------------------------------------- procedural layouts


def platform(
    *,
    center_xy: tuple[float, float],
    size_xy: tuple[float, float],
    height: float,
    yaw: float = 0.0,
    base: float = 0.0,
) -> Box:
    """A box standing on the plane z = ``base``: footprint ``size_xy`` (full sizes, m), top at
    ``height`` m."""
    if height <= base:
        raise InvalidTerrain(f"platform: height {height} m must be above its base {base} m")
    return Box(
        center=(center_xy[0], center_xy[1], (height + base) / 2),
        half_extents=(size_xy[0] / 2, size_xy[1] / 2, (height - base) / 2),
        yaw=yaw,
    )


def steps(
    *,
    num_steps: int,
    rise: float,
    run: float,
    width: float,
    start_xy: tuple[float, float] = (0.0, 0.0),
    yaw: float = 0.0,
    landing: float = 0.0,
) -> tuple[Box, ...]:
    """A staircase of ``num_steps`` boxes going up along the direction ``yaw`` from ``start_xy``.

    Step ``k`` (0-based) spans ``[k*run, (k+1)*run]`` along the stair direction (plus ``landing`` m
    for the last one), ``width`` m across, and stands on the ground with its top at ``(k+1)*rise``
    m. Each step is a box from the ground up, so the union is a solid staircase.
    """
    if num_steps < 1 or rise <= 0 or run <= 0 or width <= 0 or landing < 0:
        raise InvalidTerrain(
            f"steps: need num_steps >= 1 and rise, run, width > 0 (landing >= 0), got "
            f"{num_steps}, {rise}, {run}, {width}, {landing}"
        )
    rot = yaw_matrix(yaw)[:2, :2]
    out = []
    for k in range(num_steps):
        length = run + (landing if k == num_steps - 1 else 0.0)
        along = k * run + length / 2
        cxy = np.asarray(start_xy, float) + rot @ np.array([along, 0.0])
        out.append(
            platform(center_xy=tuple(cxy), size_xy=(length, width), height=(k + 1) * rise, yaw=yaw)
        )
    return tuple(out)


def ramp(
    *, start_xy: tuple[float, float], length: float, width: float, height: float, yaw: float = 0.0
) -> trimesh.Trimesh:
    """A wedge (convex solid) rising from the ground at ``start_xy`` to ``height`` m over ``length``
    m.

    The slope runs along the direction ``yaw``; the high end is a vertical wall. Returns a closed
    6-vertex mesh (a convex mesh solid: :class:`~meshmimic_envs.terrain.terrain.Terrain` computes
    its exact SDF).
    """
    if length <= 0 or width <= 0 or height <= 0:
        raise InvalidTerrain(
            f"ramp: length, width, height must be > 0 m, got {length}, {width}, {height}"
        )
    w = width / 2
    local = np.array(
        [
            [0, -w, 0],
            [length, -w, 0],
            [length, -w, height],
            [0, w, 0],
            [length, w, 0],
            [length, w, height],
        ],
        float,
    )
    verts = local @ yaw_matrix(yaw).T + np.array([start_xy[0], start_xy[1], 0.0])
    return trimesh.convex.convex_hull(verts)


def mesh_planes(mesh: trimesh.Trimesh) -> list[PlanarPolygon]:
    """The planar faces of a closed mesh: coplanar triangles grouped, each boundary as the convex
    hull of its vertices in the plane (exact for convex solids)."""
    from scipy.spatial import ConvexHull

    normals = np.asarray(mesh.face_normals)
    offsets = (normals * np.asarray(mesh.triangles)[:, 0]).sum(axis=1)
    keys = np.round(np.c_[normals, offsets], 6)
    out = []
    for key in np.unique(keys, axis=0):
        sel = np.all(keys == key, axis=1)
        n = normals[sel][0]
        verts = np.unique(np.asarray(mesh.triangles)[sel].reshape(-1, 3), axis=0)
        u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        uv = np.c_[verts @ u, verts @ v]
        try:
            order = ConvexHull(
                uv
            ).vertices  # counter-clockwise in (u, v), i.e. seen from the normal's side
        except Exception:  # noqa: BLE001 - collinear: not a face
            continue
        out.append(PlanarPolygon(normal=n, offset=float(n @ verts[0]), vertices=verts[order]))
    return out


def derived_planes(
    boxes: Sequence[Box], meshes: Sequence[trimesh.Trimesh], *, ground: bool
) -> tuple:
    """Planar polygons of the solids' faces; with ``ground``, faces lying on z = 0 facing down are
    left out."""
    planes: list[PlanarPolygon] = []
    for box in boxes:
        planes.extend(box.faces())
    for mesh in meshes:
        planes.extend(mesh_planes(mesh))
    if ground:
        planes = [
            p for p in planes if not (p.normal[2] < -0.999 and abs(p.vertices[:, 2]).max() < 1e-6)
        ]
    return tuple(planes)
