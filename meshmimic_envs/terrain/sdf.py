"""Exact signed distance, with its gradient, for the terrain's primitives (vectorised numpy).

Sign convention: negative inside a solid (or below the ground plane z = 0), positive outside; the
gradient is the unit vector along which the distance grows fastest (the outward normal on the
surface).

- Box (yaw about z): with ``q = |R^T (p - c)| - h``, ``d = |max(q, 0)| + min(max_k q_k, 0)``
  (Quilez's box distance), exact inside and outside; the gradient is ``R sign(p_b) max(q, 0) /
  |max(q, 0)|`` outside and ``R sign(p_b,k) e_k`` (k = argmax q) inside.
- Ground: ``d = z``, gradient ``(0, 0, 1)``.
- Closed triangle mesh: the unsigned distance is the minimum point-triangle distance (Ericson,
  Real-Time Collision Detection, 5.1.5); the sign comes from the face planes for a convex mesh
  (inside iff ``max_i n_i . p - d_i < 0``, where the depth is exactly ``-max_i (n_i . p - d_i)``),
  or from the generalised winding number (Jacobson et al. 2013, solid angles by Van Oosterom and
  Strackee 1983) otherwise.
- Union: the minimum over solids, with the gradient of the minimising solid. It is exact outside the
  union and inside any one solid; where solids overlap it under-states the depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from meshmimic_envs.terrain.primitives import Box, oriented_box

_PAIRS_PER_CHUNK = 1 << 21  # point-triangle pairs evaluated at once (bounds the temporary memory)
BRUTE_FORCE_FACES = 2000
"""Meshes with more faces are queried through trimesh's rtree (exact too, slower per face pair)."""


def box_sdf(points: np.ndarray, box: Box) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) and unit gradient (N, 3) of ``points`` (N, 3) to one box, m."""
    dist, grad = boxes_sdf(points, (box,))
    return dist, grad


def boxes_sdf(
    points: np.ndarray, boxes: tuple[Box, ...] | list[Box]
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) and gradient (N, 3) of the union of ``boxes``; ``+inf`` and 0 when
    empty."""
    if not len(boxes):
        p = np.asarray(points, dtype=np.float64)
        return np.full(len(p), np.inf), np.zeros((len(p), 3))
    centers = np.array([b.center for b in boxes])
    rots = np.array([b.rotation for b in boxes])
    halves = np.array([b.half_extents for b in boxes])
    return oriented_boxes_sdf(points, centers, rots, halves)


def _box_frame(p_cols: np.ndarray, center: np.ndarray, rot: np.ndarray) -> list[np.ndarray]:
    """Box-frame coordinates ``R^T (p - c)`` as three (N,) rows, skipping the zero terms of a yaw
    rotation."""
    d = [p_cols[k] - center[k] for k in range(3)]
    out = []
    for j in range(3):
        terms = [rot[k, j] * d[k] for k in range(3) if rot[k, j] != 0.0]
        row = terms[0] if terms else np.zeros_like(d[0])
        for t in terms[1:]:
            row = row + t
        out.append(row)
    return out


def oriented_boxes_sdf(
    points: np.ndarray, centers: np.ndarray, rotations: np.ndarray, half_extents: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) and unit gradient (N, 3) of the union of boxes in any orientation.

    ``centers`` (B, 3) m, ``rotations`` (B, 3, 3) world-from-box, ``half_extents`` (B, 3) m. Works
    on coordinate rows (3, N) so that every operation is a contiguous 1-D numpy loop.
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    cols = np.ascontiguousarray(p.T)
    best = np.full(n, np.inf)
    which = np.zeros(n, dtype=np.int64)
    frames = []
    for i in range(len(centers)):
        local = _box_frame(cols, centers[i], rotations[i])
        frames.append(local)
        q = [np.abs(local[k]) - half_extents[i, k] for k in range(3)]
        qmax = np.maximum(np.maximum(q[0], q[1]), q[2])
        outside = np.square(np.maximum(q[0], 0.0))
        outside += np.square(np.maximum(q[1], 0.0))
        outside += np.square(np.maximum(q[2], 0.0))
        dist = np.sqrt(outside, out=outside)
        dist += np.minimum(qmax, 0.0)
        if i == 0:
            best = dist
        else:
            closer = dist < best
            np.copyto(best, dist, where=closer)
            np.copyto(which, i, where=closer)
    grad_rows = np.zeros((3, n))
    for i in range(len(centers)):
        sel = np.flatnonzero(which == i) if len(centers) > 1 else None
        local = [f if sel is None else f[sel] for f in frames[i]]
        q = [np.abs(local[k]) - half_extents[i, k] for k in range(3)]
        qpos = [np.maximum(qk, 0.0) for qk in q]
        norm = np.sqrt(qpos[0] ** 2 + qpos[1] ** 2 + qpos[2] ** 2)
        out = norm > 0.0
        inv = np.divide(1.0, norm, out=np.zeros_like(norm), where=out)
        # inside: the unit axis of the nearest face (k = argmax q, first on ties)
        kx = (q[0] >= q[1]) & (q[0] >= q[2])
        ky = ~kx & (q[1] >= q[2])
        kz = ~kx & ~ky
        g = [
            np.where(out, qpos[k] * inv, onehot) * np.where(local[k] >= 0.0, 1.0, -1.0)
            for k, onehot in enumerate((kx, ky, kz))
        ]
        rot = rotations[i]
        for r in range(3):
            row = rot[r, 0] * g[0] + rot[r, 1] * g[1] + rot[r, 2] * g[2]
            if sel is None:
                grad_rows[r] = row
            else:
                grad_rows[r, sel] = row
    return best, np.ascontiguousarray(grad_rows.T)


def ground_sdf(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance ``z`` (N,) to the ground plane z = 0 and its gradient ``(0, 0, 1)`` (N,
    3)."""
    p = np.asarray(points, dtype=np.float64)
    grad = np.zeros((len(p), 3))
    grad[:, 2] = 1.0
    return p[:, 2].copy(), grad


def closest_points_on_triangles(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Closest point (N, T, 3) on each triangle (T, 3, 3) for each point (N, 3).

    Ericson's Voronoi-region test, vectorised on the barycentric coordinates ``(v, w)`` of the
    closest point ``a + v ab + w ac``; the first matching region wins, so overrides run in reverse
    order.
    """
    p = points[:, None, :]
    a, b, c = tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
    ab, ac = b - a, c - a
    ap = p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    ab_ab, ab_ac, ac_ac = (ab * ab).sum(-1), (ab * ac).sum(-1), (ac * ac).sum(-1)
    # bp . ab = d1 - |ab|^2 etc.: the dot products at b and c follow from those at a
    d3, d4 = d1 - ab_ab, d2 - ab_ac
    d5, d6 = d1 - ab_ac, d2 - ac_ac
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        wbc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        v, w = np.where(m, 1.0 - wbc, v), np.where(m, wbc, w)
        wac = d2 / (d2 - d6)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        v, w = np.where(m, 0.0, v), np.where(m, wac, w)
        m = (d6 >= 0) & (d5 <= d6)
        v, w = np.where(m, 0.0, v), np.where(m, 1.0, w)
        vab = d1 / (d1 - d3)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        v, w = np.where(m, vab, v), np.where(m, 0.0, w)
        m = (d3 >= 0) & (d4 <= d3)
        v, w = np.where(m, 1.0, v), np.where(m, 0.0, w)
        m = (d1 <= 0) & (d2 <= 0)
        v, w = np.where(m, 0.0, v), np.where(m, 0.0, w)
    return a + ab * v[..., None] + ac * w[..., None]


def winding_numbers(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Generalised winding number (N,) of a closed mesh's triangles (T, 3, 3) at points (N, 3): ~1
    inside."""
    a, b, c = (tri[None, :, k] - points[:, None, :] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    det = (a * np.cross(b, c)).sum(-1)
    div = la * lb * lc + (a * b).sum(-1) * lc + (b * c).sum(-1) * la + (c * a).sum(-1) * lb
    return (2.0 * np.arctan2(det, div)).sum(axis=1) / (4.0 * np.pi)


@dataclass(frozen=True, eq=False)
class MeshSolid:
    """A closed triangle mesh prepared for exact distance queries (see :func:`mesh_sdf`)."""

    triangles: np.ndarray  # (T, 3, 3) m
    face_normals: np.ndarray  # (T, 3) outward
    convex: bool
    plane_normals: np.ndarray  # (P, 3) unique face planes (convex only)
    plane_offsets: np.ndarray  # (P,) m
    box: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    """(center, rotation, half extents) when the mesh is a box in any orientation (closed form)."""
    mesh: trimesh.Trimesh | None = None
    """The mesh itself when it is large (queried through trimesh's rtree, not brute force)."""
    """(center, rotation, half extents) when the mesh is a box in any orientation: the closed-form
    path."""

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh) -> MeshSolid:
        tri = np.asarray(mesh.triangles, dtype=np.float64)
        normals = np.asarray(mesh.face_normals, dtype=np.float64)
        convex = bool(mesh.is_convex)
        offsets = (normals * tri[:, 0]).sum(axis=1)
        planes = np.unique(np.round(np.c_[normals, offsets], 9), axis=0)
        obb = oriented_box(mesh) if convex else None
        box = None if obb is None else (obb[0], obb[2], obb[1])
        large = None if len(tri) <= BRUTE_FORCE_FACES else mesh
        return cls(tri, normals, convex, planes[:, :3], planes[:, 3], box, large)


def mesh_sdf(points: np.ndarray, solid: MeshSolid) -> tuple[np.ndarray, np.ndarray]:
    """Exact signed distance (N,) and unit gradient (N, 3) of points (N, 3) to a closed mesh, m."""
    p = np.asarray(points, dtype=np.float64)
    if solid.box is not None:
        center, rot, half = solid.box
        return oriented_boxes_sdf(p, center[None], rot[None], half[None])
    if solid.mesh is not None:
        return _large_mesh_sdf(p, solid)
    n, t = len(p), len(solid.triangles)
    dist = np.empty(n)
    grad = np.empty((n, 3))
    chunk = max(1, _PAIRS_PER_CHUNK // max(t, 1))
    for lo in range(0, n, chunk):
        q = p[lo : lo + chunk]
        cp = closest_points_on_triangles(q, solid.triangles)  # (n, T, 3)
        d2 = np.square(q[:, None, :] - cp).sum(-1)
        k = d2.argmin(axis=1)
        rows = np.arange(len(q))
        nearest = cp[rows, k]
        unsigned = np.sqrt(d2[rows, k])
        if solid.convex:
            plane = q @ solid.plane_normals.T - solid.plane_offsets  # (n, P)
            inside = plane.max(axis=1) < 0.0
        else:
            inside = winding_numbers(q, solid.triangles) > 0.5
        diff = q - nearest
        with np.errstate(divide="ignore", invalid="ignore"):
            g = diff / unsigned[:, None]
        on_surface = unsigned < 1e-12
        g[on_surface] = solid.face_normals[k[on_surface]]
        g[inside] *= -1.0
        d = np.where(inside, -unsigned, unsigned)
        if solid.convex and inside.any():
            # Inside a convex solid the depth is the distance to the nearest face plane (same value,
            # but the
            # gradient is that plane's normal, which is well defined on the medial axis too).
            j = plane[inside].argmax(axis=1)
            d[inside] = plane[inside, j]
            g[inside] = solid.plane_normals[j]
        dist[lo : lo + chunk] = d
        grad[lo : lo + chunk] = g
    return dist, grad


def _large_mesh_sdf(p: np.ndarray, solid: MeshSolid) -> tuple[np.ndarray, np.ndarray]:
    """Exact SDF of a mesh with many faces: closest points from trimesh's rtree query, sign from its
    inside test (ray parity)."""
    nearest, unsigned, face = trimesh.proximity.closest_point(solid.mesh, p)
    inside = solid.mesh.contains(p)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = (p - nearest) / unsigned[:, None]
    on_surface = unsigned < 1e-12
    g[on_surface] = solid.face_normals[face[on_surface]]
    g[inside] *= -1.0
    return np.where(inside, -unsigned, unsigned), g


def union_sdf(parts: list[tuple[np.ndarray, np.ndarray]], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise minimum of several (dist (N,), grad (N, 3)) pairs, with the minimiser's
    gradient."""
    dist = np.full(n, np.inf)
    grad = np.zeros((n, 3))
    for d, g in parts:
        closer = d < dist
        dist = np.where(closer, d, dist)
        grad[closer] = g[closer]
    return dist, grad
