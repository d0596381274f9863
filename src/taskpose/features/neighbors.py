"""Fixed-radius neighbour search as CSR arrays, the input of the SHOT kernels.

A uniform grid of cells of edge R over the points, sorted by cell key; each
centre scans the 3 x 3 rows of cells around its own, each row one contiguous
key range found by binary search. Compiled with numba and parallel over
centres, so that no Python list is built per centre (scipy's
``cKDTree.query_ball_point`` builds one, and at a few hundred neighbours per
centre those lists dominate its time). Results are the same set (inclusive radius).
"""
from __future__ import annotations

import contextlib
import warnings

import numba
import numpy as np
from numba import prange

__all__ = ["radius_neighbors", "RadiusGrid", "quiet_threading_warning"]


@contextlib.contextmanager
def quiet_threading_warning():
    """Silence numba's notice that Open3D's bundled TBB is too old (numba then uses OpenMP)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="The TBB threading layer requires TBB")
        yield

_MAX_KEYS = 2 ** 62


class RadiusGrid:
    """Points bucketed in cubic cells of edge ``radius``, ready for repeated queries.

    Parameters
    ----------
    points : (N, 3) float64, metres, finite
    radius : float > 0, metres
    """

    def __init__(self, points: np.ndarray, radius: float):
        pts = np.ascontiguousarray(points, dtype=np.float64)
        self.radius = float(radius)
        self.origin = pts.min(axis=0) if len(pts) else np.zeros(3)
        cells = np.floor((pts - self.origin) / self.radius)
        dims = (cells.max(axis=0) + 1) if len(pts) else np.ones(3)
        self.usable = bool(np.prod(dims.astype(np.float64)) < _MAX_KEYS)
        if not self.usable:       # absurdly small radius for the extent: callers fall back to a kd-tree
            return
        self.dims = dims.astype(np.int64)
        c = cells.astype(np.int64)
        keys = (c[:, 0] * self.dims[1] + c[:, 1]) * self.dims[2] + c[:, 2]
        self.order = np.argsort(keys, kind="stable").astype(np.int64)
        self.keys = np.ascontiguousarray(keys[self.order])
        self.sorted_points = np.ascontiguousarray(pts[self.order])

    def query(self, centres: np.ndarray):
        """CSR neighbours of each centre: ``(indptr (K+1,) int64, indices (M,) int64)``."""
        centres = np.ascontiguousarray(centres, dtype=np.float64)
        counts = np.zeros(len(centres), dtype=np.int64)
        args = (self.sorted_points, self.keys, self.origin, self.radius, self.dims, centres)
        indptr = np.zeros(len(centres) + 1, dtype=np.int64)
        nothing = np.empty(0, dtype=np.int64)
        with quiet_threading_warning():
            _scan(*args, False, indptr, self.order, counts, nothing)
        np.cumsum(counts, out=indptr[1:])
        indices = np.empty(int(indptr[-1]), dtype=np.int64)
        _scan(*args, True, indptr, self.order, counts, indices)
        return indptr, indices


@numba.njit(cache=True)
def _row_ranges(keys, origin, h, dims, cx, cy, cz, ranges):
    """Start/stop positions in ``keys`` of the 3 x 3 cell rows around a centre; returns how many."""
    fx = np.floor((cx - origin[0]) / h)
    fy = np.floor((cy - origin[1]) / h)
    fz = np.floor((cz - origin[2]) / h)
    if fx < -1 or fy < -1 or fz < -1 or fx > dims[0] or fy > dims[1] or fz > dims[2]:
        return 0
    ix, iy, iz = int(fx), int(fy), int(fz)
    z0 = max(iz - 1, 0)
    z1 = min(iz + 1, dims[2] - 1)
    if z0 > z1:
        return 0
    n = 0
    for x in range(max(ix - 1, 0), min(ix + 1, dims[0] - 1) + 1):
        for y in range(max(iy - 1, 0), min(iy + 1, dims[1] - 1) + 1):
            base = (x * dims[1] + y) * dims[2]
            ranges[n, 0] = np.searchsorted(keys, base + z0, side="left")
            ranges[n, 1] = np.searchsorted(keys, base + z1, side="right")
            n += 1
    return n


@numba.njit(parallel=True, cache=True)
def _scan(sp, keys, origin, h, dims, centres, fill, indptr, order, counts, out):
    """The points within ``h`` of each centre: counted into ``counts[k]``, and with ``fill``
    also written (their original indices, ``order``) into ``out[indptr[k]:]``.

    Run twice, to count and then to fill: the counts size the CSR arrays, so that each
    centre writes its own slice in parallel.
    """
    r2 = h * h
    for k in prange(centres.shape[0]):
        ranges = np.empty((9, 2), dtype=np.int64)
        cx, cy, cz = centres[k, 0], centres[k, 1], centres[k, 2]
        n = _row_ranges(keys, origin, h, dims, cx, cy, cz, ranges)
        c = 0
        for q in range(n):
            for i in range(ranges[q, 0], ranges[q, 1]):
                dx = sp[i, 0] - cx
                dy = sp[i, 1] - cy
                dz = sp[i, 2] - cz
                if dx * dx + dy * dy + dz * dz <= r2:
                    if fill:
                        out[indptr[k] + c] = order[i]
                    c += 1
        counts[k] = c


def _kdtree_neighbors(points, centres, radius):
    from scipy.spatial import cKDTree

    lists = cKDTree(points).query_ball_point(centres, radius, workers=-1, return_sorted=False)
    counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    indptr = np.zeros(len(lists) + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    indices = np.fromiter((j for x in lists for j in x), dtype=np.int64, count=int(indptr[-1]))
    return indptr, indices


def radius_neighbors(points, centres, radius: float, method: str = "grid"):
    """Points within ``radius`` of each centre, as CSR arrays.

    Parameters
    ----------
    points : (N, 3) float, metres
    centres : (K, 3) float, metres
    radius : float, metres (inclusive: |p - c| <= radius)
    method : "grid" (numba, default) or "kdtree" (scipy ``cKDTree.query_ball_point``)

    Returns
    -------
    indptr : (K + 1,) int64; the neighbours of centre k are ``indices[indptr[k]:indptr[k+1]]``
    indices : (M,) int64 indices into ``points``, in no particular order
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    centres = np.ascontiguousarray(centres, dtype=np.float64).reshape(-1, 3)
    if method == "grid":
        grid = RadiusGrid(pts, radius)
        if grid.usable:
            return grid.query(centres)
    elif method != "kdtree":
        raise ValueError(f"radius_neighbors: method must be 'grid' or 'kdtree', got {method!r}")
    return _kdtree_neighbors(pts, centres, radius)
