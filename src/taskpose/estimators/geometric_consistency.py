"""GC: geometric consistency grouping (Chen & Bhanu 2007; the paper's eq. GC; PCL's GeometricConsistencyGrouping)."""
from __future__ import annotations

import numba
import numpy as np

from .base import EstimationError
from .kabsch import best_group_fit
from .ransac import _resolution
from .stage import CorrespondenceEstimator

__all__ = ["GeometricConsistencyEstimator", "gc_clusters"]


@numba.njit(cache=True)
def _gc_clusters(src, dst, gc_size, gc_threshold):
    n = src.shape[0]
    taken = np.zeros(n, dtype=np.bool_)
    label = -np.ones(n, dtype=np.int64)
    members = np.empty(n, dtype=np.int64)
    n_clusters = 0
    for i in range(n):
        if taken[i]:
            continue
        members[0] = i
        size = 1
        for j in range(n):
            if j == i or taken[j]:
                continue
            good = True
            for m in range(size):
                k = members[m]
                ds = 0.0
                dm = 0.0
                for a in range(3):
                    ds += (dst[k, a] - dst[j, a]) ** 2
                    dm += (src[k, a] - src[j, a]) ** 2
                if abs(np.sqrt(ds) - np.sqrt(dm)) > gc_size:
                    good = False
                    break
            if good:
                members[size] = j
                size += 1
        if size > gc_threshold:
            for m in range(size):
                taken[members[m]] = True
                label[members[m]] = n_clusters
            n_clusters += 1
    return label, n_clusters


def gc_clusters(src, dst, gc_size: float, gc_threshold: int) -> list[np.ndarray]:
    """Clusters of geometrically consistent correspondences, as PCL's GeometricConsistencyGrouping.

    Correspondences are taken in the given order (sort them by descriptor
    distance first). Each not yet taken correspondence seeds a cluster; every
    other free correspondence j joins when it is consistent with every current
    member k: | |x_k - x_j| - |x'_k - x'_j| | <= gc_size (eq. GC). A cluster with
    more than ``gc_threshold`` members is kept and its members are taken.

    Parameters
    ----------
    src, dst : (N, 3) float, model and scene points of the correspondences (metres)

    Returns
    -------
    list of (n_k,) int arrays, indices into the correspondences, in creation order.
    """
    src = np.ascontiguousarray(src, dtype=np.float64)
    dst = np.ascontiguousarray(dst, dtype=np.float64)
    label, n = _gc_clusters(src, dst, float(gc_size), int(gc_threshold))
    return [np.flatnonzero(label == c) for c in range(n)]


class GeometricConsistencyEstimator(CorrespondenceEstimator):
    """GC: clusters of pairwise-consistent correspondences; the largest refined cluster gives the pose.

    Chen & Bhanu 2007, as the paper (eq. GC) and PCL's
    GeometricConsistencyGrouping: seeds in order of descriptor distance,
    consistency with every member of the cluster, clusters of more than
    ``gc_threshold`` correspondences, each refined by RANSAC with inlier
    distance ``gc_size`` (10000 iterations at most); the cluster with the most
    inliers gives the pose. Departures: the pose is the least-squares refit on
    the RANSAC inliers (PCL returns the best 3-point hypothesis), RANSAC stops
    early at 0.999 confidence, and ties in descriptor distance keep their
    input order (PCL's sort is not stable). The other clusters' poses are
    offered to the verification stage (``verify``, see ``stage``).

    Parameters
    ----------
    gc_size : float or None, consistency threshold tau_GC in metres; None = 2 x the keypoint voxel
    gc_threshold : int, minimum cluster size (a cluster needs more members than this)
    **stage : the options every correspondence method shares (``stage.StageOptions``): seed, verify,
        voxel, keypoint_voxel, support_radius, max_correspondences (default 3000), describe_fn, match_fn
        (seed: of the RANSAC)

    The score is the number of RANSAC inliers of the chosen cluster.
    """

    name = "gc"

    def __init__(self, *, gc_size: float | None = None, gc_threshold: int = 5, ransac_iterations: int = 10000, **stage):
        self.gc_size = gc_size
        self.gc_threshold = gc_threshold
        self.ransac_iterations = ransac_iterations
        self._init_stage(stage)  # seed, verify and the feature stage: StageOptions

    def _group(self, src, dst, corr, model_features, scene_features, rng):
        size = self.gc_size if self.gc_size is not None else _resolution(self)
        order = np.argsort(corr.distance, kind="stable")
        clusters = gc_clusters(src[order], dst[order], size, self.gc_threshold)
        if not clusters:
            raise EstimationError(f"no cluster of more than {self.gc_threshold} consistent correspondences")
        groups = [order[c] for c in clusters]
        k, res, others = best_group_fit(groups, src, dst, size, max_iterations=self.ransac_iterations, rng=rng)
        if res is None:
            raise EstimationError("RANSAC failed on every cluster")
        idx = groups[k]
        return res.T, float(res.n_inliers), {"n_clusters": len(clusters), "cluster_size": int(len(idx)),
                                              "n_inliers": res.n_inliers, "hypotheses": others}
