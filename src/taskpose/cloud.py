"""The point cloud type shared by the dataset, the features and the estimators, and a cloud's diameter."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PointCloud", "diameter"]


@dataclass(frozen=True)
class PointCloud:
    """A point cloud in one frame, metres.

    Attributes
    ----------
    points : (N, 3) float64, metres
    normals : (N, 3) float64 unit vectors, or None
    colors : (N, 3) uint8 RGB, or None
    frame : name of the frame the points are expressed in ("sensor", "model", ...)
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    frame: str = "sensor"

    def __post_init__(self):
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"PointCloud.points: expected shape (N, 3), got {pts.shape}")
        object.__setattr__(self, "points", pts)
        for name, dtype in (("normals", np.float64), ("colors", np.uint8)):
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=dtype)
            if arr.shape != pts.shape:
                raise ValueError(f"PointCloud.{name}: expected shape {pts.shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return len(self.points)

    def select(self, index) -> "PointCloud":
        """The subset of points at ``index`` (boolean mask or integer indices)."""
        return PointCloud(self.points[index],
                          None if self.normals is None else self.normals[index],
                          None if self.colors is None else self.colors[index], self.frame)

    def transformed(self, T_new_old, frame: str) -> "PointCloud":
        """The cloud expressed in another frame: x_new = R x_old + t."""
        T = np.asarray(T_new_old, dtype=np.float64)
        pts = self.points @ T[:3, :3].T + T[:3, 3]
        nrm = None if self.normals is None else self.normals @ T[:3, :3].T
        return PointCloud(pts, nrm, self.colors, frame)


def diameter(points, max_points: int | None = None) -> float:
    """The largest distance between two points (BOP's model diameter), in the unit of ``points``.

    Exact: the farthest pair lies on the convex hull, so only the hull's vertices are compared
    (every point when the cloud is flat or degenerate).

    Parameters
    ----------
    points : (N, 3) float
    max_points : int or None, keep this many points (evenly strided) first, for a bounded cost
        on large clouds; None compares them all

    Returns
    -------
    float, 0.0 with fewer than 2 points
    """
    from scipy.spatial import ConvexHull, QhullError
    from scipy.spatial.distance import pdist

    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        return 0.0
    if max_points is not None and len(pts) > max_points:
        pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(int)]
    try:
        pts = pts[ConvexHull(pts).vertices]
    except (QhullError, ValueError):
        pass
    return float(pdist(pts).max())
