"""SI: search of inliers by local and global voting (Buch, Yang, Kruger, Petersen 2014; Buch et al. 2017)."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .base import EstimationError
from .kabsch import ransac_rigid
from .ransac import _resolution
from .stage import CorrespondenceEstimator

__all__ = ["SearchOfInliersEstimator", "otsu_threshold", "edge_similarity", "local_votes", "global_votes",
           "lrf_poses"]


def otsu_threshold(values, bins: int = 256, value_range: tuple[float, float] | None = None) -> float:
    """Otsu's (1979) threshold maximising the between-class variance of ``values`` (a histogram of ``bins``).

    ``value_range`` fixes the histogram's range (default: the values' min and max).
    Returns the upper edge of the last bin of the lower class.
    """
    values = np.asarray(values, dtype=np.float64)
    lo, hi = (float(values.min()), float(values.max())) if value_range is None else map(float, value_range)
    if hi <= lo:
        return hi
    hist, edges = np.histogram(values, bins=int(bins), range=(lo, hi))
    p = hist / max(hist.sum(), 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)
    mu = np.cumsum(p * centres)
    mu_t = mu[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mu_t * w0 - mu) ** 2 / (w0 * (1 - w0))
    between = np.nan_to_num(between, nan=-1.0, posinf=-1.0)
    return float(edges[int(np.argmax(between)) + 1])


def edge_similarity(src, dst, i, j) -> tuple[np.ndarray, np.ndarray]:
    """Edge-length similarity of correspondence pairs (i, j) and the scene edge lengths.

    Returns ``min(|x_i - x_j| / |x'_i - x'_j|, inverse)`` (1 = the rigid ideal, 0 for a
    zero-length edge) and ``|x'_i - x'_j|``; i, j broadcast (index arrays).
    """
    dm = np.linalg.norm(src[i] - src[j], axis=-1)
    ds = np.linalg.norm(dst[i] - dst[j], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.minimum(dm / ds, ds / dm)
    return np.nan_to_num(s, nan=0.0, posinf=0.0), ds


def local_votes(src, dst, voter, k: int, similarity: float, max_edge: float):
    """Local voting: each correspondence polled by the voters among its ``k`` nearest correspondences.

    The neighbours are the ``k`` nearest scene points of other correspondences;
    only neighbours with ``voter`` True vote (the distinctive ones), and a vote
    is accepted when the pair's edge-length similarity is >= ``similarity``
    and the scene edge is at most ``max_edge``.

    Returns ``(accepted (N,), polled (N,))`` vote counts.
    """
    n = len(dst)
    kk = min(int(k) + 1, n)
    _, nn = cKDTree(dst).query(dst, k=kk)
    nn = np.asarray(nn).reshape(n, kk)[:, 1:]
    sim, ds = edge_similarity(src, dst, np.arange(n)[:, None], nn)
    polled = voter[nn]
    ok = polled & (sim >= similarity) & (ds <= max_edge)
    return ok.sum(axis=1), polled.sum(axis=1)


def lrf_poses(src, dst, model_lrf, scene_lrf) -> np.ndarray:
    """The pose each correspondence implies alone through its two local reference frames.

    model_lrf, scene_lrf : (N, 3, 3) rows = axes. R = L_s^T L_m maps the model
    frame onto the scene, t = x' - R x. Returns (N, 4, 4).
    """
    R = np.einsum("nji,njk->nik", scene_lrf, model_lrf)
    T = np.tile(np.eye(4), (len(src), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = dst - np.einsum("nij,nj->ni", R, src)
    return T


def global_votes(src, dst, poses, candidates, threshold: float, similarity: float, max_edge: float):
    """Global voting: each correspondence's own pose checked against the ``candidates``.

    A candidate c' (not c itself) accepts the vote of c when the pair is locally
    consistent (as in ``local_votes``) and the pose of c maps the model point
    of c' within ``threshold`` of its scene point.

    Returns ``(accepted (N,), polled (N,))`` vote counts.
    """
    n = len(src)
    cand = np.asarray(candidates, dtype=np.int64)
    moved = np.einsum("nij,mj->nmi", poses[:, :3, :3], src[cand]) + poses[:, None, :3, 3]
    close = ((moved - dst[cand][None]) ** 2).sum(axis=2) < threshold ** 2
    sim, ds = edge_similarity(src, dst, np.arange(n)[:, None], cand[None, :])
    other = np.arange(n)[:, None] != cand[None, :]
    ok = other & close & (sim >= similarity) & (ds <= max_edge)
    return ok.sum(axis=1), other.sum(axis=1)


class SearchOfInliersEstimator(CorrespondenceEstimator):
    """SI: local voting, then global voting, one combined score, Otsu's threshold, pose from the inliers.

    Buch et al. 2014 ("In search of inliers: 3D correspondence by local and
    global voting", CVPR; extended 2017), in the form of its authors' CoViS
    library (``CorrespondenceVoting``):

    - local voting: each correspondence c is polled by the distinctive
      correspondences (Lowe ratio below ``ratio_threshold``) among its ``k``
      nearest ones in the scene; a vote is accepted when the edge lengths
      between the two model points and the two scene points agree,
      min(d/d', d'/d) >= ``similarity`` (and the scene edge is no longer than the
      model's bounding-box diagonal / ``similarity``); s_L(c) = accepted / polled;
    - global voting: c's own pose, from its model and scene local reference
      frames, is checked against the ``k`` correspondences of highest s_L
      (outside c): a vote is accepted when the pair is locally consistent and
      the pose maps the other's model point within ``inlier_distance`` of its
      scene point;
    - the combined score is s(c) = (local + global accepted) / (local + global
      polled) and Otsu's threshold on s (histogram of sqrt(N) bins over [0, 1])
      selects the inliers;
    - the pose is a RANSAC fit over the selected inliers (3-point hypotheses,
      inliers within 2 x the keypoint voxel, refit on the inliers), as the
      paper's other methods refine their groups.

    Departures: none in the voting; the neighbourhoods are taken in the scene
    (each scene keypoint has one correspondence, as CoViS requires of its
    query side). Without local reference frames (``group`` on bare points) SI
    cannot vote globally and fails.

    Parameters
    ----------
    k : int, neighbours polled in each voting stage (CoViS: 250)
    similarity : float in (0, 1], edge-length similarity of a consistent pair (CoViS: 0.9)
    ratio_threshold : float, Lowe ratio below which a correspondence votes (CoViS: 0.8);
        with no ratios the median descriptor distance is the cut, as CoViS
    inlier_distance : float or None, metres, of the global vote; None = 5 x the
        voxel of the surface (CoViS: 5 x the resolution)
    ransac_iterations : int, hypotheses of the final fit
    **stage : the options every correspondence method shares (``stage.StageOptions``): seed, verify,
        voxel, keypoint_voxel, support_radius, max_correspondences (default 3000), describe_fn, match_fn

    The score is the number of RANSAC inliers of the final pose.
    """

    name = "si"

    def __init__(self, *, k: int = 250, similarity: float = 0.9, ratio_threshold: float = 0.8,
                 inlier_distance: float | None = None, ransac_iterations: int = 1000, **stage):
        self.k = k
        self.similarity = similarity
        self.ratio_threshold = ratio_threshold
        self.inlier_distance = inlier_distance
        self.ransac_iterations = ransac_iterations
        self._init_stage(stage)  # seed, verify and the feature stage: StageOptions

    def scores(self, src, dst, corr, model_features, scene_features) -> np.ndarray:
        """The combined score s(c) in [0, 1] of every correspondence, (N,)."""
        if model_features is None or scene_features is None or getattr(model_features, "lrf", None) is None:
            raise EstimationError("SI needs the local reference frames of model and scene features")
        n = len(src)
        ratio = np.asarray(corr.ratio, dtype=np.float64)
        if np.isfinite(ratio).any():
            voter = np.nan_to_num(ratio, nan=np.inf) < self.ratio_threshold
        else:
            voter = corr.distance < np.median(corr.distance)
        sim = float(self.similarity)
        diag = float(np.linalg.norm(np.ptp(np.asarray(model_features.keypoints), axis=0)))
        max_edge = diag / sim if diag > 0 else np.inf
        k = min(int(self.k), n - 1)
        acc_l, pol_l = local_votes(src, dst, voter, k, sim, max_edge)
        s_local = np.where(pol_l > 0, acc_l / np.maximum(pol_l, 1), 0.0)
        poses = lrf_poses(src, dst, np.asarray(model_features.lrf, dtype=np.float64)[corr.model],
                          np.asarray(scene_features.lrf, dtype=np.float64)[corr.scene])
        poses = np.nan_to_num(poses, nan=1e9)  # an undefined LRF aligns nothing
        if self.inlier_distance is not None:
            d = float(self.inlier_distance)
        else:
            stage = getattr(self, "stage_", None)
            d = 5.0 * (float(stage["voxel"]) if stage else self.diameter_ / 100.0)
        best = np.argsort(-s_local, kind="stable")[:k]
        acc_g, pol_g = global_votes(src, dst, poses, best, d, sim, max_edge)
        return (acc_l + acc_g) / np.maximum(pol_l + pol_g, 1)

    def _group(self, src, dst, corr, model_features, scene_features, rng):
        if len(src) < 4:
            raise EstimationError("SI needs at least 4 correspondences")
        s = self.scores(src, dst, corr, model_features, scene_features)
        if s.max() <= 0:
            raise EstimationError("no correspondence received a vote")
        cut = otsu_threshold(s, bins=max(2, int(np.sqrt(len(s)) + 0.5)), value_range=(0.0, 1.0))
        inl = np.flatnonzero(s > cut)
        if len(inl) < 3:
            inl = np.argsort(-s, kind="stable")[:3]
        d = _resolution(self)
        res = ransac_rigid(src[inl], dst[inl], d, max_iterations=int(self.ransac_iterations), rng=rng,
                           confidence=0.999, keep=self._n_alternatives())
        if res.T is None:
            raise EstimationError("no pose from the selected inliers")
        return res.T, float(res.n_inliers), {"n_selected": int(len(inl)), "n_inliers": res.n_inliers,
                                              "hypotheses": list(res.alternatives)}
