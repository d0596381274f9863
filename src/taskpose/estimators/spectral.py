"""ST: the spectral technique of Leordeanu & Hebert 2005, with the paper's rigidity affinity (eq. rigid)."""
from __future__ import annotations

import numba
import numpy as np

from .base import EstimationError
from .kabsch import residuals, rigid_fit
from .ransac import _resolution
from .stage import CorrespondenceEstimator, StageOptions

__all__ = ["SpectralEstimator", "rigidity_affinity", "principal_eigenvector", "spectral_select"]


def rigidity_affinity(src, dst, descriptor_similarity=None, min_affinity: float = 0.8) -> np.ndarray:
    """The affinity matrix M of the paper's eq. (rigid).

    M_ij = min(|x_i - x_j| / |x'_i - x'_j|, |x'_i - x'_j| / |x_i - x_j|) for i != j,
    set to 0 below ``min_affinity`` (and where a distance is zero); M_ii is the
    descriptor similarity of correspondence i (1 when not given).

    Parameters
    ----------
    src, dst : (N, 3) float, model and scene points (metres)
    descriptor_similarity : (N,) float in [0, 1] or None

    Returns
    -------
    M : (N, N) float32, symmetric, non-negative
    """
    src = np.ascontiguousarray(src, dtype=np.float64)
    dst = np.ascontiguousarray(dst, dtype=np.float64)
    n = len(src)
    diag = np.ones(n) if descriptor_similarity is None else np.asarray(descriptor_similarity, dtype=np.float64)
    return _affinity(src, dst, float(min_affinity), np.ascontiguousarray(diag))


@numba.njit(cache=True)
def _affinity(src, dst, min_affinity, diag):
    n = src.shape[0]
    M = np.zeros((n, n), dtype=np.float32)
    for i in range(n):
        M[i, i] = diag[i]
        for j in range(i + 1, n):
            dm = np.sqrt((src[i, 0] - src[j, 0]) ** 2 + (src[i, 1] - src[j, 1]) ** 2 + (src[i, 2] - src[j, 2]) ** 2)
            ds = np.sqrt((dst[i, 0] - dst[j, 0]) ** 2 + (dst[i, 1] - dst[j, 1]) ** 2 + (dst[i, 2] - dst[j, 2]) ** 2)
            if dm <= 0.0 or ds <= 0.0:
                continue
            a = dm / ds if dm < ds else ds / dm
            if a >= min_affinity:
                M[i, j] = a
                M[j, i] = a
    return M


def principal_eigenvector(M, *, tol: float = 1e-7, max_iter: int = 500) -> np.ndarray:
    """Principal eigenvector of a non-negative symmetric matrix, (N,) >= 0, unit norm.

    Lanczos (``scipy.sparse.linalg.eigsh``, largest algebraic eigenvalue) from a
    uniform start vector, so the result is deterministic; power iteration when
    Lanczos does not converge. By Perron-Frobenius the vector can be taken >= 0.
    """
    n = M.shape[0]
    if n > 2:
        from scipy.sparse.linalg import ArpackNoConvergence, eigsh
        try:
            _, vec = eigsh(np.asarray(M, dtype=np.float64), k=1, which="LA", v0=np.ones(n), tol=1e-10)
            v = np.abs(vec[:, 0])
            return v / np.linalg.norm(v)
        except ArpackNoConvergence:
            pass
    v = np.full(n, 1.0 / np.sqrt(n), dtype=np.float64)
    Mf = np.asarray(M, dtype=np.float32)
    for _ in range(max_iter):
        w = (Mf @ v.astype(np.float32)).astype(np.float64)
        norm = np.linalg.norm(w)
        if norm == 0:
            return np.zeros(n)
        w /= norm
        if np.abs(w - v).max() < tol:
            v = w
            break
        v = w
    return np.abs(v)


def spectral_select(M, v, scene_index, model_index, eps: float = 1e-9) -> np.ndarray:
    """Greedy inlier selection of Leordeanu & Hebert 2005 on the eigenvector ``v``.

    Repeatedly accept the remaining correspondence with the largest v_i, then
    remove it and every remaining correspondence in conflict with it: one that
    shares its scene or model point (the one-to-one constraint) or has zero
    affinity with it (incompatible with the accepted set); stop when the
    largest remaining v_i is 0 or nothing remains.

    Returns the accepted indices in acceptance order.
    """
    alive = np.ones(len(v), dtype=bool)
    chosen = []
    scene_index = np.asarray(scene_index)
    model_index = np.asarray(model_index)
    while alive.any():
        cand = np.where(alive, v, -1.0)
        i = int(np.argmax(cand))
        if cand[i] <= eps:
            break
        chosen.append(i)
        conflict = (scene_index == scene_index[i]) | (model_index == model_index[i]) | (M[i] <= 0)
        alive &= ~conflict
    return np.asarray(chosen, dtype=np.int64)


class SpectralEstimator(CorrespondenceEstimator):
    """ST: principal eigenvector of the rigidity affinity matrix, greedy selection with conflict removal.

    Leordeanu & Hebert 2005 ("A spectral technique for correspondence problems
    using pairwise constraints", ICCV) as the paper describes it: the pairwise
    affinity is the rigidity ratio of eq. (rigid), zero below
    ``min_affinity``; the diagonal is the descriptor similarity
    1 - d_i / max(d); the principal eigenvector is computed once; inliers are
    accepted greedily by eigenvector value, removing conflicting
    correspondences, until the value is zero or none remain. The pose is the
    least-squares fit to the accepted set. Departure: L&H's affinity is a
    Gaussian of the distance difference; the paper's ratio replaces it.

    Parameters
    ----------
    min_affinity : float in (0, 1), affinities below it are set to zero
    **stage : the options every correspondence method shares (``stage.StageOptions``): seed, verify,
        voxel, keypoint_voxel, support_radius, max_correspondences (default 2000), describe_fn, match_fn
        (seed unused: the method is deterministic)

    The score is the number of accepted correspondences within the default
    distance threshold (2 x the keypoint voxel) of the pose.
    """

    name = "st"

    # 2000 correspondences at most, where the others keep 3000: the affinity matrix is quadratic in
    # them. Kept as this method's default so that its results do not change.
    default_options = StageOptions(max_correspondences=2000)

    def __init__(self, *, min_affinity: float = 0.9, **stage):
        self.min_affinity = min_affinity
        self._init_stage(stage)  # seed, verify and the feature stage: StageOptions

    def _group(self, src, dst, corr, model_features, scene_features, rng):
        dmax = float(np.max(corr.distance)) if len(corr) else 0.0
        sim = 1.0 - corr.distance / dmax if dmax > 0 else np.ones(len(corr))
        M = rigidity_affinity(src, dst, sim, self.min_affinity)
        v = principal_eigenvector(M)
        chosen = spectral_select(M, v, corr.scene, corr.model)
        if len(chosen) < 3:
            raise EstimationError(f"spectral selection kept {len(chosen)} correspondences")
        T = rigid_fit(src[chosen], dst[chosen])
        support = int((residuals(T, src[chosen], dst[chosen]) < _resolution(self)).sum())
        return T, float(support), {"n_selected": int(len(chosen)), "n_inliers": support}
