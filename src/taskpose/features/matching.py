"""Descriptor matching: each scene descriptor's nearest model descriptor in L2."""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .correspondences import Correspondences

__all__ = ["match", "nearest_two"]


def _as_descriptors(d, name: str) -> np.ndarray:
    try:
        arr = np.asarray(d, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"not a numeric (n, dim) array: {exc}", field=name) from None
    if arr.ndim != 2:
        raise InputError(f"expected shape (n, dim), got {arr.shape}", field=name)
    if np.isinf(arr).any():
        raise InputError("infinite values", field=name)
    return arr


def nearest_two(queries: np.ndarray, base: np.ndarray, block: int = 2048):
    """Exact nearest and second-nearest rows of ``base`` for each query row (L2).

    Brute force, ``|a|^2 + |b|^2 - 2 a.b`` through BLAS in blocks of query rows: faster
    than a kd-tree in 352 dimensions and exact.

    Parameters
    ----------
    queries : (Q, D) float64, finite
    base : (B, D) float64, finite, B >= 1
    block : int, query rows per matrix product; lowered so that a block's distance
        matrix stays under 2^24 doubles (128 MB)

    Returns
    -------
    index : (Q, 2) int64, nearest then second nearest (second = -1 when B == 1)
    distance : (Q, 2) float64, L2 distances (second = inf when B == 1)
    """
    Q, B = len(queries), len(base)
    block = max(1, min(int(block), (1 << 24) // max(B, 1)))
    index = np.full((Q, 2), -1, dtype=np.int64)
    dist = np.full((Q, 2), np.inf)
    bb = np.einsum("ij,ij->i", base, base)
    for s in range(0, Q, block):
        q = queries[s:s + block]
        d2 = bb[None, :] - 2.0 * (q @ base.T)
        d2 += np.einsum("ij,ij->i", q, q)[:, None]
        rows = np.arange(len(q))
        if B >= 2:
            two = np.argpartition(d2, 1, axis=1)[:, :2]
            v = d2[rows[:, None], two]
            swap = v[:, 1] < v[:, 0]
            two[swap] = two[swap][:, ::-1]
        else:
            two = np.zeros((len(q), 1), dtype=np.int64)
        index[s:s + block, :two.shape[1]] = two
        # Distances recomputed directly: the expanded form loses precision near 0.
        for c in range(two.shape[1]):
            diff = q - base[two[:, c]]
            dist[s:s + block, c] = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    return index, dist


def match(scene_desc, model_desc, *, max_distance: float | None = None, max_ratio: float | None = None,
          block: int = 2048) -> Correspondences:
    """Each scene descriptor's nearest model descriptor in L2, with the ratio test's ratio.

    The paper matched with a randomized kd-tree (FLANN); this search is exact.
    Rows with any NaN (keypoints SHOT could not describe) are skipped on both sides.

    Parameters
    ----------
    scene_desc : (S, D) float, scene descriptors
    model_desc : (M, D) float, model descriptors
    max_distance : float, optional; keep matches with L2 distance <= this
        (PCL's correspondence-grouping tutorial keeps squared distance < 0.25 for
        SHOT, i.e. ``max_distance=0.5``)
    max_ratio : float, optional; keep matches with nearest / second-nearest <= this
        (Lowe's ratio test)
    block : int, scene rows per matrix product

    Returns
    -------
    Correspondences : scene row, model row, L2 distance, ratio = nearest / second
        nearest distance (1.0 when there is a single model descriptor or both
        distances are 0), in scene order.
    """
    S = _as_descriptors(scene_desc, "scene_desc")
    M = _as_descriptors(model_desc, "model_desc")
    if S.shape[1] != M.shape[1]:
        raise InputError(f"descriptor lengths differ: scene {S.shape[1]}, model {M.shape[1]}",
                         field="model_desc")
    s_ok = np.flatnonzero(~np.isnan(S).any(axis=1))
    m_ok = np.flatnonzero(~np.isnan(M).any(axis=1))
    if len(s_ok) == 0 or len(m_ok) == 0:
        return Correspondences(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    idx, dist = nearest_two(np.ascontiguousarray(S[s_ok]), np.ascontiguousarray(M[m_ok]), block=block)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(dist[:, 1] > 0, dist[:, 0] / dist[:, 1], 1.0)
    ratio[~np.isfinite(dist[:, 1])] = 1.0
    keep = np.ones(len(s_ok), dtype=bool)
    if max_distance is not None:
        keep &= dist[:, 0] <= float(max_distance)
    if max_ratio is not None:
        keep &= ratio <= float(max_ratio)
    return Correspondences(s_ok[keep], m_ok[idx[keep, 0]], dist[keep, 0], ratio[keep])
