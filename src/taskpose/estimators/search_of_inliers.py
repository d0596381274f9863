"""SI: search of inliers by local and global voting (Buch, Yang, Kruger, Petersen 2014; Buch et al. 2017)."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .base import EstimationError
from .kabsch import alignment_votes, ransac_rigid, residuals, rigid_fit, rigid_fit_batch
from .ransac import _resolution
from .stage import CorrespondenceEstimator

__all__ = ["SearchOfInliersEstimator", "otsu_threshold", "local_scores", "global_scores"]


def otsu_threshold(values, bins: int = 256) -> float:
    """Otsu's (1979) threshold maximising the between-class variance of ``values`` (a histogram of ``bins``)."""
    values = np.asarray(values, dtype=np.float64)
    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        return hi
    hist, edges = np.histogram(values, bins=bins, range=(lo, hi))
    p = hist / hist.sum()
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)
    mu = np.cumsum(p * centres)
    mu_t = mu[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mu_t * w0 - mu) ** 2 / (w0 * (1 - w0))
    between = np.nan_to_num(between, nan=-1.0, posinf=-1.0)
    return float(edges[int(np.argmax(between)) + 1])


def _pair_similarity(src, dst, i, j):
    """The rigidity ratio min(d/d', d'/d) between correspondences i and j (0 for coincident points)."""
    dm = np.linalg.norm(src[i] - src[j], axis=-1)
    ds = np.linalg.norm(dst[i] - dst[j], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.minimum(dm / ds, ds / dm)
    return np.nan_to_num(s, nan=0.0, posinf=0.0)


def local_scores(src, dst, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Local voting: mean pairwise similarity of each correspondence with its k nearest (in the scene).

    Returns ``s_L (N,)`` and the neighbour indices ``(N, k)``.
    """
    n = len(dst)
    kk = min(k + 1, n)
    _, nn = cKDTree(dst).query(dst, k=kk)
    nn = np.asarray(nn).reshape(n, kk)[:, 1:]
    s = _pair_similarity(src, dst, np.arange(n)[:, None], nn)
    return s.mean(axis=1), nn


def global_scores(src, dst, neighbours, n_samples: int, threshold: float, rng) -> np.ndarray:
    """Global voting: the fraction of sampled transformations that align each correspondence.

    Each sample is a correspondence drawn at random with two of its local
    neighbours; its rigid fit votes for every correspondence outside the sample
    that it maps within ``threshold``.
    """
    n = len(src)
    k = neighbours.shape[1]
    if k < 2:
        return np.zeros(n)
    seeds = rng.integers(0, n, size=n_samples)
    a = rng.integers(0, k, size=n_samples)
    b = rng.integers(0, k - 1, size=n_samples)
    b = b + (b >= a)
    idx = np.stack([seeds, neighbours[seeds, a], neighbours[seeds, b]], axis=1)
    Ts = rigid_fit_batch(src[idx], dst[idx])
    votes = alignment_votes(Ts, src, dst, threshold, idx)  # a sample's own points do not vote
    return votes / n_samples


class SearchOfInliersEstimator(CorrespondenceEstimator):
    """SI: local voting x global voting, Otsu threshold, pose from the inliers.

    Buch et al. 2014 ("In search of inliers: 3D correspondence by local and
    global voting", CVPR) and 2017, as the paper describes it: the local score
    s_L(c) is the mean pairwise similarity of c with its ``k`` nearest
    correspondences in the scene (the rigidity ratio of eq. rigid); the global
    score s_G(c) is the fraction of ``n_samples`` sampled transformations that
    align c within ``inlier_distance``, each fitted to a correspondence and two
    of its local neighbours, not counting the sample's own points; the
    combined score is s(c) = s_L(c) s_G(c); Otsu's threshold on s splits
    inliers from outliers; the pose is fitted to the inliers.
    Departures: Buch et al. use a Gaussian penalty on the distance difference
    for the pairwise score and sample from local neighbourhoods with their own
    weighting; the rigidity ratio and uniform seeds are used here. With
    ``pose="ransac"`` (default) the pose is a RANSAC fit over the Otsu
    inliers (as GC and HG refine their groups), since on whole-image SHOT
    matches the Otsu set still holds outliers that spoil a plain
    least-squares fit (``pose="lsq"``).

    Parameters
    ----------
    k : int, local neighbourhood size
    n_samples : int, transformations sampled for the global vote
    inlier_distance : float or None, metres; None = 2 x the keypoint voxel
    pose : "ransac" or "lsq"
    seed : int or None
    voxel, keypoint_voxel, support_radius, max_correspondences, describe_fn, match_fn : the feature stage

    The score is the number of inliers within ``inlier_distance`` of the pose.
    """

    name = "si"

    def __init__(self, *, k: int = 10, n_samples: int = 3000, inlier_distance: float | None = None,
                 pose: str = "ransac", seed: int | None = 0, voxel=None, keypoint_voxel=None, support_radius=None,
                 max_correspondences: int | None = 3000, describe_fn=None, match_fn=None):
        self.k = k
        self.n_samples = n_samples
        self.inlier_distance = inlier_distance
        self.pose = pose
        self.seed = seed
        self.voxel = voxel
        self.keypoint_voxel = keypoint_voxel
        self.support_radius = support_radius
        self.max_correspondences = max_correspondences
        self.describe_fn = describe_fn
        self.match_fn = match_fn

    def _group(self, src, dst, corr, model_features, scene_features, rng):
        if len(src) < 4:
            raise EstimationError("SI needs at least 4 correspondences")
        d = self.inlier_distance if self.inlier_distance is not None else _resolution(self)
        s_local, nn = local_scores(src, dst, self.k)
        s_global = global_scores(src, dst, nn, int(self.n_samples), d, rng)
        s = s_local * s_global
        if s.max() <= 0:
            raise EstimationError("no correspondence received a global vote")
        inl = np.flatnonzero(s > otsu_threshold(s))
        if len(inl) < 3:
            inl = np.argsort(-s, kind="stable")[:3]
        if self.pose == "ransac":
            res = ransac_rigid(src[inl], dst[inl], d, max_iterations=1000, rng=rng, confidence=0.999)
            T, support = res.T, res.n_inliers
        else:
            T = rigid_fit(src[inl], dst[inl])
            support = int((residuals(T, src[inl], dst[inl]) < d).sum())
        if T is None:
            raise EstimationError("no pose from the selected inliers")
        return T, float(support), {"n_selected": int(len(inl)), "n_inliers": support}
