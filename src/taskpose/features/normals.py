"""Surface normals by least-squares plane fitting, with PCL's orientation rules."""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ._checks import as_points, as_radius

__all__ = ["estimate_normals", "DEFAULT_K"]

DEFAULT_K = 16   # neighbours of the plane fit when neither radius nor k is given


def estimate_normals(points, radius: float | None = None, k: int | None = None, viewpoint=None,
                     outward: bool = False) -> np.ndarray:
    """Unit normals of the least-squares plane through each point's neighbourhood.

    The normal is the eigenvector of the smallest eigenvalue of the neighbourhood's
    covariance (PCL ``NormalEstimation``; computed with Open3D's ``estimate_normals``).

    Parameters
    ----------
    points : (N, 3) float, metres
    radius : float, metres, neighbourhood radius; with ``k`` too, at most ``k``
        neighbours within ``radius`` (Open3D's hybrid search)
    k : int, number of nearest neighbours; default 16 when neither is given
    viewpoint : (3,) float, metres, optional; normals are flipped to face it
        (PCL ``flipNormalTowardsViewpoint``: n . (v - p) >= 0). Use the sensor
        origin, (0, 0, 0) in the sensor frame, for scenes.
    outward : bool; for closed models: orient the normals consistently over the
        surface by propagation along the minimum spanning tree of the
        k-nearest-neighbour graph weighted by 1 - |n_i . n_j| (Hoppe et al. 1992,
        what Open3D's ``orient_normals_consistent_tangent_plane`` does, which took
        13 s for 20k points here), starting in each connected part from its point
        of largest x, whose normal must point to +x (it lies on the part's convex
        hull). Exclusive with ``viewpoint``. Without either, the sign of each
        normal is arbitrary.

    Returns
    -------
    (N, 3) float64 unit normals. Points with fewer than 3 neighbours get the
    normal Open3D returns for them (a default axis); none are NaN.
    """
    import open3d as o3d

    pts = as_points(points)
    if viewpoint is not None and outward:
        raise InputError("give either a viewpoint (scenes) or outward=True (models), not both",
                         field="viewpoint")
    if k is not None:
        if isinstance(k, bool) or int(k) != k or int(k) < 3:
            raise InputError(f"must be an integer >= 3, got {k!r}", field="k")
        k = int(k)
    if radius is not None:
        radius = as_radius(radius)
    if radius is None and k is None:
        k = DEFAULT_K
    if radius is not None and k is not None:
        param = o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=k)
    elif radius is not None:
        param = o3d.geometry.KDTreeSearchParamRadius(radius=radius)
    else:
        param = o3d.geometry.KDTreeSearchParamKNN(knn=k)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.estimate_normals(param, fast_normal_computation=False)
    nrm = np.asarray(pcd.normals).copy()
    if outward and len(pts) > 1:
        nrm = _orient_outward(pts, nrm, min(k or DEFAULT_K, len(pts) - 1))
    if viewpoint is not None:
        v = np.asarray(viewpoint, dtype=np.float64).reshape(-1)
        if v.shape != (3,) or not np.isfinite(v).all():
            raise InputError(f"expected a finite (3,) position, got {viewpoint!r}", field="viewpoint")
        flip = ((v - pts) * nrm).sum(axis=1) < 0
        nrm[flip] *= -1
    return nrm


def _orient_outward(pts: np.ndarray, nrm: np.ndarray, k: int) -> np.ndarray:
    """Consistent signs by propagation along the MST of the kNN graph (Hoppe et al. 1992)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
    from scipy.spatial import cKDTree

    n = len(pts)
    _, nb = cKDTree(pts).query(pts, k=k + 1, workers=-1)
    rows = np.repeat(np.arange(n), k)
    cols = nb[:, 1:].reshape(-1)
    keep = cols < n
    rows, cols = rows[keep], cols[keep]
    # Small positive floor: csgraph treats explicit zeros as missing edges.
    w = 1.0 - np.abs((nrm[rows] * nrm[cols]).sum(axis=1)) + 1e-9
    graph = coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    graph = graph.maximum(graph.T)
    tree = minimum_spanning_tree(graph)
    tree = tree + tree.T
    n_comp, labels = connected_components(tree, directed=False)
    out = nrm.copy()
    for c in range(n_comp):
        members = np.flatnonzero(labels == c)
        root = members[np.argmax(pts[members, 0])]
        if out[root, 0] < 0:
            out[root] *= -1
        order, pred = breadth_first_order(tree, root, directed=False, return_predecessors=True)
        for i in order[1:]:     # parents come before children in BFS order
            if out[i] @ out[pred[i]] < 0:
                out[i] *= -1
    return out
