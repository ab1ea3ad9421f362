"""The interaction mesh (Ho et al. 2010; OmniRetarget) and its Laplacian-coordinate energy.

Per frame, the vertices are the ``K`` scaled human keypoints followed by terrain surface samples:
the nearest samples to each keypoint (dense near the body; far samples alone leave the energy blind
to the local interaction, as MeshMimic notes) and a fixed spread over the whole scene. A Delaunay
tetrahedralisation (``scipy.spatial.Delaunay``) of the human's vertices gives the topology; the
Laplacian coordinate of vertex ``i`` with neighbours ``N(i)`` (uniform weights) is::

    delta_i(V) = v_i - (1 / |N(i)|) sum_{j in N(i)} v_j,      i.e.  Delta = L V,  L = I - D^-1 A

The robot's mesh has the same topology, the robot keypoints ``X`` (forward kinematics) in place of
the human's and the terrain vertices fixed (or moved with a deformed terrain, see :mod:`augment`).
Energy::

    E(X) = sum_i || delta_i(V_robot) - delta_i(V_human) ||^2
         = || L_K (X - X_h) + L_T (T_r - T_h) ||_F^2

with ``L_K``, ``L_T`` the keypoint and terrain columns of ``L``. Its gradient is ``dE/dX = 2 L_K^T
R`` with the residual ``R = L (V_robot - V_human)`` (n, 3); the residual's Jacobian (row-major
flattening) is ``kron(L_K, I_3)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from meshmimic_envs.errors import RetargetFailed


@dataclass(frozen=True, eq=False)
class InteractionMesh:
    """One frame's interaction mesh (see the module docstring)."""

    vertices_human: np.ndarray  # (n, 3) m: K human keypoints, then terrain vertices
    terrain_robot: np.ndarray  # (n - K, 3) m: terrain vertices of the robot's mesh
    num_keypoints: int
    laplacian: np.ndarray  # (n, n) L = I - D^-1 A
    simplices: np.ndarray  # (S, 4) vertex indices of the tetrahedra

    @property
    def keypoints_human(self) -> np.ndarray:
        return self.vertices_human[: self.num_keypoints]

    @property
    def offset(self) -> np.ndarray:
        """``(n, 3)`` constant part of the residual, ``L_T (T_r - T_h)``."""
        k = self.num_keypoints
        return self.laplacian[:, k:] @ (self.terrain_robot - self.vertices_human[k:])

    def residual(self, keypoints_robot: np.ndarray) -> np.ndarray:
        """``(n, 3)`` Laplacian-coordinate differences ``L (V_robot - V_human)``."""
        k = self.num_keypoints
        return self.laplacian[:, :k] @ (keypoints_robot - self.keypoints_human) + self.offset

    def residual_jacobian(self) -> np.ndarray:
        """``(3n, 3K)`` Jacobian of the row-major flattened residual w.r.t. the flattened
        keypoints."""
        return np.kron(self.laplacian[:, : self.num_keypoints], np.eye(3))


def laplacian_matrix(num_vertices: int, simplices: np.ndarray) -> np.ndarray:
    """Uniform graph Laplacian ``L = I - D^-1 A`` (n, n) of the edges of ``simplices``."""
    adj = np.zeros((num_vertices, num_vertices), dtype=bool)
    s = np.asarray(simplices)
    for a in range(s.shape[1]):
        for b in range(a + 1, s.shape[1]):
            adj[s[:, a], s[:, b]] = True
            adj[s[:, b], s[:, a]] = True
    deg = adj.sum(axis=1)
    if np.any(deg == 0):
        raise RetargetFailed(
            f"interaction mesh: vertices {np.flatnonzero(deg == 0).tolist()} have no edge"
        )
    return np.eye(num_vertices) - adj / deg[:, None]


def select_terrain_vertices(
    keypoints: np.ndarray,
    pool_tree: cKDTree,
    far_index: np.ndarray,
    *,
    per_keypoint: int,
    radius: float,
) -> np.ndarray:
    """Indices into the terrain pool: ``per_keypoint`` nearest within ``radius`` of each keypoint +
    far ones."""
    near = []
    if per_keypoint > 0:
        dist, idx = pool_tree.query(keypoints, k=per_keypoint, distance_upper_bound=radius)
        near = idx[np.isfinite(dist)].ravel()
    return np.unique(
        np.concatenate([np.asarray(near, dtype=int), np.asarray(far_index, dtype=int)])
    )


def build_interaction_mesh(
    keypoints_human: np.ndarray, terrain_human: np.ndarray, terrain_robot: np.ndarray | None = None
) -> InteractionMesh:
    """The interaction mesh of one frame: keypoints (K, 3) + terrain vertices (M, 3), Delaunay
    topology.

    ``terrain_robot`` (M, 3) are the same terrain vertices in the robot's scene (default:
    identical). Qhull runs with ``QJ`` (joggle) so that coplanar ground samples all become vertices.
    """
    keypoints_human = np.asarray(keypoints_human, dtype=float)
    terrain_human = np.asarray(terrain_human, dtype=float).reshape(-1, 3)
    vertices = np.concatenate([keypoints_human, terrain_human])
    if len(vertices) < 5:
        raise RetargetFailed(f"interaction mesh needs >= 5 vertices, got {len(vertices)}")
    try:
        tri = Delaunay(vertices, qhull_options="QJ")
    except Exception as exc:  # scipy.spatial.QhullError
        raise RetargetFailed(
            f"interaction mesh: Delaunay tetrahedralisation failed: {exc}"
        ) from exc
    lap = laplacian_matrix(len(vertices), tri.simplices)
    t_r = (
        terrain_human.copy()
        if terrain_robot is None
        else np.asarray(terrain_robot, dtype=float).reshape(-1, 3)
    )
    return InteractionMesh(vertices, t_r, len(keypoints_human), lap, tri.simplices)


def laplacian_energy(mesh: InteractionMesh, keypoints_robot: np.ndarray) -> float:
    """``E = ||L (V_robot - V_human)||_F^2``, m^2."""
    r = mesh.residual(keypoints_robot)
    return float(np.sum(r * r))


def laplacian_energy_grad(mesh: InteractionMesh, keypoints_robot: np.ndarray) -> np.ndarray:
    """``dE/dX = 2 L_K^T R`` (K, 3), m."""
    return 2.0 * mesh.laplacian[:, : mesh.num_keypoints].T @ mesh.residual(keypoints_robot)
