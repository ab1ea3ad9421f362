"""Point-cloud normals: local PCA estimates and a consistent outward orientation.

Normals: the eigenvector of the smallest eigenvalue of the covariance of each point's ``k`` nearest
neighbours (Hoppe et al., "Surface reconstruction from unorganized points", SIGGRAPH 1992, section
3.2). Orientation: Hoppe's propagation along a minimum spanning tree of the k-nearest-neighbour
graph with edge weights ``1 - |n_i . n_j|`` (section 3.3), rooted in each connected component at its
highest point, whose normal is turned upwards (for terrain, the highest point lies on a top face
seen from above).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

from meshmimic_envs.errors import InvalidTerrain


def estimate_normals(points: np.ndarray, k: int = 24, tree: cKDTree | None = None) -> np.ndarray:
    """Unit normals (N, 3) of points (N, 3): PCA of the ``k`` nearest neighbours (any sign)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        raise InvalidTerrain(f"estimate_normals: need at least 3 points, got {len(p)}")
    k = int(min(k, len(p)))
    tree = tree or cKDTree(p)
    _, idx = tree.query(p, k=k)
    nbr = p[idx]  # (N, k, 3)
    nbr = nbr - nbr.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nbr, nbr)
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0]


def orient_normals(
    points: np.ndarray, normals: np.ndarray, k: int = 12, tree: cKDTree | None = None
) -> np.ndarray:
    """Normals (N, 3) flipped to a consistent orientation (Hoppe's MST propagation)."""
    p = np.asarray(points, dtype=np.float64)
    n = np.array(normals, dtype=np.float64)
    count = len(p)
    k = int(min(k + 1, count))
    tree = tree or cKDTree(p)
    _, idx = tree.query(p, k=k)
    rows = np.repeat(np.arange(count), k - 1)
    cols = idx[:, 1:].ravel()
    weight = 1.0 - np.abs((n[rows] * n[cols]).sum(axis=1)) + 1e-6
    graph = coo_matrix((weight, (rows, cols)), shape=(count, count)).tocsr()
    graph = graph.maximum(graph.T)
    tree_graph = minimum_spanning_tree(graph)
    tree_graph = tree_graph.maximum(tree_graph.T)
    ncomp, labels = connected_components(tree_graph, directed=False)
    for comp in range(ncomp):
        members = np.flatnonzero(labels == comp)
        root = members[np.argmax(p[members, 2])]
        if n[root, 2] < 0:
            n[root] *= -1.0
        order, pred = breadth_first_order(
            tree_graph, root, directed=False, return_predecessors=True
        )
        for node in order[1:]:
            if n[node] @ n[pred[node]] < 0.0:
                n[node] *= -1.0
    return n
