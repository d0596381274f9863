"""Input checks shared by the feature stages: each names the offending argument."""
from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["as_points", "as_normals", "as_radius", "as_keypoints"]


def as_points(points, name: str = "points", allow_empty: bool = False) -> np.ndarray:
    """``points`` as a C-contiguous (N, 3) float64 array of finite values."""
    try:
        arr = np.ascontiguousarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"not a numeric (N, 3) array: {exc}", field=name) from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"expected shape (N, 3), got {arr.shape}", field=name)
    if len(arr) == 0 and not allow_empty:
        raise InputError("empty point cloud", field=name)
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise InputError(f"{int(bad.sum())} non-finite point(s), first at row {int(np.flatnonzero(bad)[0])}",
                         field=name)
    return arr


def as_normals(normals, n_points: int, name: str = "normals") -> np.ndarray:
    """``normals`` as (N, 3) float64 matching the points; NaN rows are allowed (skipped, as PCL does)."""
    if normals is None:
        raise InputError("normals are required", field=name)
    try:
        arr = np.ascontiguousarray(normals, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"not a numeric (N, 3) array: {exc}", field=name) from None
    if arr.shape != (n_points, 3):
        raise InputError(f"expected shape ({n_points}, 3) to match the points, got {arr.shape}", field=name)
    if np.isinf(arr).any():
        raise InputError("infinite values", field=name)
    return arr


def as_radius(radius, name: str = "radius") -> float:
    """A finite, strictly positive length in metres."""
    try:
        r = float(radius)
    except (TypeError, ValueError):
        raise InputError(f"not a number: {radius!r}", field=name) from None
    if not np.isfinite(r) or r <= 0.0:
        raise InputError(f"must be a finite positive length in metres, got {radius!r}", field=name)
    return r


def as_keypoints(keypoints, points: np.ndarray, name: str = "keypoints"):
    """Keypoints as (centres (K, 3) float64, indices (K,) int64 or None).

    ``keypoints`` is either a (K,) integer array of indices into ``points`` or a (K, 3)
    array of positions.
    """
    arr = np.asarray(keypoints)
    if arr.ndim == 1 and (arr.dtype.kind in "iu" or arr.size == 0):
        idx = arr.astype(np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= len(points)):
            bad = idx[(idx < 0) | (idx >= len(points))][0]
            raise InputError(f"index {int(bad)} outside the cloud of {len(points)} points", field=name)
        return np.ascontiguousarray(points[idx]), idx
    if arr.ndim == 2 and arr.shape[1] == 3:
        return as_points(arr, name=name, allow_empty=True), None
    raise InputError(f"expected (K,) integer indices or (K, 3) positions, got shape {arr.shape} "
                     f"dtype {arr.dtype}", field=name)
