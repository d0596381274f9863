"""Voxel-grid downsampling and uniform keypoint selection (PCL VoxelGrid / UniformSampling)."""
from __future__ import annotations

import numpy as np

from ._checks import as_points, as_radius

__all__ = ["voxel_downsample", "uniform_keypoints"]


def _voxel_labels(points: np.ndarray, voxel: float):
    """Integer cell of each point, (N, 3); its voxel's rank in lexicographic cell order, (N,); counts."""
    # Voxels are anchored at the origin, as PCL's grids are (floor(x / leaf)).
    cells = np.floor(points / voxel).astype(np.int64)
    lo = cells.min(axis=0)
    dims = cells.max(axis=0) - lo + 1
    if np.prod(dims.astype(np.float64)) < 2.0 ** 62:
        # One int64 key per cell, ordered as the cells are lexicographically: a 1-D unique is fast.
        c = cells - lo
        keys = (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]
        _, labels, counts = np.unique(keys, return_inverse=True, return_counts=True)
    else:
        _, labels, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    return cells, labels.reshape(-1), counts


def voxel_downsample(points, voxel: float) -> np.ndarray:
    """The centroid of the points in each occupied voxel (PCL ``VoxelGrid``).

    Parameters
    ----------
    points : (N, 3) float, metres
    voxel : float, edge of the cubic voxel, metres

    Returns
    -------
    (M, 3) float64, metres, one centroid per occupied voxel, in the order of the
    voxels' integer coordinates (lexicographic), so the result does not depend on
    the order of the input points.

    >>> voxel_downsample([[0, 0, 0], [0.0004, 0, 0], [0.002, 0, 0]], 0.001)
    array([[0.0002, 0.    , 0.    ],
           [0.002 , 0.    , 0.    ]])
    """
    pts = as_points(points)
    voxel = as_radius(voxel, name="voxel")
    _, labels, counts = _voxel_labels(pts, voxel)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, labels, pts)
    return sums / counts[:, None]


def uniform_keypoints(points, voxel: float) -> np.ndarray:
    """Indices of the input point nearest each occupied voxel's centre (PCL ``UniformSampling``).

    Parameters
    ----------
    points : (N, 3) float, metres
    voxel : float, edge of the cubic voxel, metres (PCL's search radius of UniformSampling)

    Returns
    -------
    (K,) int64 indices into ``points``, one per occupied voxel, ascending.
    """
    pts = as_points(points)
    voxel = as_radius(voxel, name="voxel")
    cells, labels, counts = _voxel_labels(pts, voxel)
    centres = (cells + 0.5) * voxel
    d2 = ((pts - centres) ** 2).sum(axis=1)
    # Per voxel, the point of smallest distance to the centre (ties: lowest index).
    order = np.lexsort((np.arange(len(pts)), d2, labels))
    first = np.ones(len(order), dtype=bool)
    first[1:] = labels[order[1:]] != labels[order[:-1]]
    return np.sort(order[first]).astype(np.int64)

