"""Rigid fits shared by every method: least squares (Kabsch/Umeyama) and RANSAC over correspondences."""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["rigid_fit", "rigid_fit_batch", "RansacResult", "ransac_rigid", "best_group_fit", "residuals", "score_hypotheses",
           "alignment_votes"]


def rigid_fit(src, dst, weights=None) -> np.ndarray:
    """Least-squares rigid transform with ``dst ~ R @ src + t`` (Arun 1987, Umeyama 1991 without scale).

    Parameters
    ----------
    src, dst : (N, 3) float, N >= 3 (metres)
    weights : (N,) float >= 0 or None

    Returns
    -------
    T : (4, 4) float64, maps src coordinates to dst coordinates
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"rigid_fit: expected two (N, 3) arrays, got {src.shape} and {dst.shape}")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    return rigid_fit_batch(src[None], dst[None], w[None])[0]


def rigid_fit_batch(src, dst, weights=None) -> np.ndarray:
    """``rigid_fit`` over a batch: src, dst (B, n, 3), weights (B, n) or None -> (B, 4, 4)."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if weights is None:
        w = np.ones(src.shape[:2])
    else:
        w = np.asarray(weights, dtype=np.float64)
    wsum = np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
    wn = (w / wsum)[..., None]
    cs = (wn * src).sum(axis=1)
    cd = (wn * dst).sum(axis=1)
    H = np.einsum("bni,bnj->bij", wn * (src - cs[:, None]), dst - cd[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("bij,bjk->bik", U, Vt)))
    d[d == 0] = 1.0
    D = np.zeros_like(H)
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d  # reflection guard
    R = np.einsum("bji,bjk,blk->bil", Vt, D, U)  # V D U^T
    T = np.tile(np.eye(4), (len(src), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = cd - np.einsum("bij,bj->bi", R, cs)
    return T


def residuals(T, src, dst) -> np.ndarray:
    """Euclidean residuals ``|R src + t - dst|``: T (4,4) -> (N,), or (B,4,4) -> (B,N)."""
    T = np.asarray(T)
    if T.ndim == 2:
        return np.linalg.norm(src @ T[:3, :3].T + T[:3, 3] - dst, axis=1)
    moved = np.einsum("bij,nj->bni", T[:, :3, :3], src) + T[:, None, :3, 3]
    return np.linalg.norm(moved - dst[None], axis=2)


@numba.njit(cache=True)
def _score(T, src, dst, thr2):
    B, N = T.shape[0], src.shape[0]
    counts = np.zeros(B, dtype=np.int64)
    cost = np.zeros(B)
    thr = np.sqrt(thr2)
    for b in range(B):
        M = T[b]
        c = 0
        e = 0.0
        for n in range(N):
            x, y, z = src[n, 0], src[n, 1], src[n, 2]
            dx = M[0, 0] * x + M[0, 1] * y + M[0, 2] * z + M[0, 3] - dst[n, 0]
            dy = M[1, 0] * x + M[1, 1] * y + M[1, 2] * z + M[1, 3] - dst[n, 1]
            dz = M[2, 0] * x + M[2, 1] * y + M[2, 2] * z + M[2, 3] - dst[n, 2]
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < thr2:
                c += 1
                e += np.sqrt(r2)
            else:
                e += thr
        counts[b] = c
        cost[b] = e
    return counts, cost


@numba.njit(cache=True)
def _votes(T, src, dst, thr2, exclude):
    B, N = T.shape[0], src.shape[0]
    votes = np.zeros(N)
    for b in range(B):
        M = T[b]
        for n in range(N):
            if n == exclude[b, 0] or n == exclude[b, 1] or n == exclude[b, 2]:
                continue
            x, y, z = src[n, 0], src[n, 1], src[n, 2]
            dx = M[0, 0] * x + M[0, 1] * y + M[0, 2] * z + M[0, 3] - dst[n, 0]
            dy = M[1, 0] * x + M[1, 1] * y + M[1, 2] * z + M[1, 3] - dst[n, 1]
            dz = M[2, 0] * x + M[2, 1] * y + M[2, 2] * z + M[2, 3] - dst[n, 2]
            if dx * dx + dy * dy + dz * dz < thr2:
                votes[n] += 1.0
    return votes


def score_hypotheses(Ts, src, dst, threshold: float):
    """Inlier counts (B,) int and MSAC costs (B,) of hypotheses Ts (B, 4, 4) on the correspondences."""
    return _score(np.ascontiguousarray(Ts, dtype=np.float64), np.ascontiguousarray(src, dtype=np.float64),
                  np.ascontiguousarray(dst, dtype=np.float64), float(threshold) ** 2)


def alignment_votes(Ts, src, dst, threshold: float, exclude) -> np.ndarray:
    """(N,) number of hypotheses that map each correspondence within ``threshold``, skipping ``exclude`` (B, 3)."""
    return _votes(np.ascontiguousarray(Ts, dtype=np.float64), np.ascontiguousarray(src, dtype=np.float64),
                  np.ascontiguousarray(dst, dtype=np.float64), float(threshold) ** 2,
                  np.ascontiguousarray(exclude, dtype=np.int64))


@dataclass(frozen=True)
class RansacResult:
    """Best hypothesis of ``ransac_rigid``.

    T : (4, 4) float64 or None ; inliers : (N,) bool ; iterations : hypotheses drawn ;
    alternatives : tuple of (4, 4), the next best distinct hypotheses, refitted, best first
    (only with ``keep > 0``)
    """

    T: np.ndarray | None
    inliers: np.ndarray
    iterations: int
    alternatives: tuple = ()

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


def best_group_fit(groups, src, dst, threshold: float, *, max_iterations: int, rng):
    """``ransac_rigid`` (confidence 0.999) on each group of correspondences in turn; the best fit.

    Parameters
    ----------
    groups : sequence of index arrays into ``src``/``dst`` (clusters, Hough peaks), in the order tried
    src, dst : (M, 3) float, model and scene points of the correspondences
    threshold : float, inlier distance (metres); max_iterations, rng : of each RANSAC

    Returns
    -------
    k : position in ``groups`` of the group whose fit has the most inliers (the first of equals),
        None when no group gives a pose
    res : its RansacResult (None with k)
    others : list of (4, 4), the other groups' poses, most inliers first
    """
    best_k, best, fits = None, None, []
    for k, idx in enumerate(groups):
        res = ransac_rigid(src[idx], dst[idx], threshold, max_iterations=int(max_iterations), rng=rng,
                           confidence=0.999)
        if res.T is None:
            continue
        fits.append((res.n_inliers, res.T))
        if best is None or res.n_inliers > best.n_inliers:
            best_k, best = k, res
    if best is None:
        return None, None, []
    return best_k, best, [T for _, T in sorted(fits, key=lambda x: -x[0]) if T is not best.T]


def ransac_rigid(src, dst, threshold: float, *, max_iterations: int = 1000, rng=None,
                 confidence: float | None = 0.99, refit: bool = True, batch: int = 128,
                 samples=None, keep: int = 0) -> RansacResult:
    """RANSAC over correspondences (Fischler & Bolles 1981): 3-point rigid hypotheses, inliers within ``threshold``.

    Parameters
    ----------
    src, dst : (N, 3) float, matched points (model, scene), metres
    threshold : inlier distance, metres (``d_RANSAC``)
    max_iterations : hypotheses at most (``N_RANSAC``)
    rng : numpy Generator, int or None
    confidence : stop early once a better hypothesis is this unlikely (PCL's adaptive
        stopping); None draws all ``max_iterations``
    refit : re-estimate the best hypothesis on all its inliers (least squares), then
        recount them once with the refitted pose
    batch : hypotheses evaluated per vectorised step
    samples : (H, 3) int or None, fixed minimal samples instead of random ones (tests)
    keep : also return up to this many next-best hypotheses (by inlier count, the
        best 4 of every batch pooled), each unlike the best and the others kept (rotation
        differing by more than 0.25 rad or translation by more than 3 x ``threshold``),
        refitted on their inliers: candidates for a later verification

    Returns
    -------
    RansacResult ; ``T`` None when N < 3.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    n = len(src)
    if n < 3:
        return RansacResult(None, np.zeros(n, bool), 0)
    rng = np.random.default_rng(rng)
    best_count, best_T, best_cost = -1, None, np.inf
    drawn, needed = 0, max_iterations
    pool = []
    while drawn < min(needed, max_iterations):
        b = min(batch, max_iterations - drawn)
        if samples is not None:
            idx = np.asarray(samples[drawn:drawn + b])
            if len(idx) == 0:
                break
            b = len(idx)
        else:
            idx = _three_distinct(rng, n, b)
        drawn += b
        Ts = rigid_fit_batch(src[idx], dst[idx])
        counts, cost = score_hypotheses(Ts, src, dst, threshold)  # ties broken by the MSAC cost
        ranked = np.lexsort((cost, -counts))
        k = int(ranked[0])
        if keep > 0:
            pool.extend((int(counts[r]), float(cost[r]), Ts[r]) for r in ranked[:4])
        if counts[k] > best_count or (counts[k] == best_count and cost[k] < best_cost):
            best_count, best_T, best_cost = int(counts[k]), Ts[k], float(cost[k])
            if confidence is not None and samples is None:
                frac = best_count / n
                p_good = max(frac ** 3, 1e-12)
                needed = int(np.ceil(np.log(1 - confidence) / np.log1p(-min(p_good, 1 - 1e-12))))
    inliers = residuals(best_T, src, dst) < threshold
    T = best_T
    if refit and inliers.sum() >= 3:
        T2 = rigid_fit(src[inliers], dst[inliers])
        inl2 = residuals(T2, src, dst) < threshold
        if inl2.sum() >= inliers.sum():
            T, inliers = T2, inl2
    return RansacResult(T, inliers, drawn, _alternatives(pool, T, src, dst, threshold, keep) if keep > 0 else ())


def _alternatives(pool, T_best, src, dst, threshold, keep):
    """Up to ``keep`` distinct next-best hypotheses of the pool, refitted on their inliers."""
    def unlike(A, B):
        cos = np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2, -1, 1)
        return np.arccos(cos) > 0.25 or np.linalg.norm(A[:3, 3] - B[:3, 3]) > 3 * threshold

    out = []
    for count, _, H in sorted(pool, key=lambda x: (-x[0], x[1])):
        if len(out) >= keep or count < 3:
            break
        inl = residuals(H, src, dst) < threshold
        H2 = rigid_fit(src[inl], dst[inl]) if inl.sum() >= 3 else H
        if all(unlike(H2, X) for X in [T_best, *out]):
            out.append(H2)
    return tuple(out)


def _three_distinct(rng: np.random.Generator, n: int, b: int) -> np.ndarray:
    """(b, 3) indices in [0, n), distinct within each row."""
    i = rng.integers(0, n, size=b)
    j = rng.integers(0, n - 1, size=b)
    j = j + (j >= i)
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    k = rng.integers(0, n - 2, size=b)
    k = k + (k >= lo)
    k = k + (k >= hi)
    return np.stack([i, j, k], axis=1)
