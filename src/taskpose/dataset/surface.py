"""Point clouds sampled on triangle meshes (model clouds of mesh-only datasets, symmetry search)."""
from __future__ import annotations

import numpy as np

from ..cloud import PointCloud

__all__ = ["sample_mesh_cloud"]


def sample_mesh_cloud(vertices, faces, colors=None, spacing: float = 1e-3, seed=0,
                      max_points: int = 200_000) -> PointCloud:
    """Points sampled uniformly on a triangle mesh, about one per ``spacing``² of area.

    Parameters
    ----------
    vertices : (V, 3) float, metres; faces : (F, 3) int; colors : (V, 3) uint8 or None
    """
    rng = np.random.default_rng(seed)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    n = int(np.clip(area.sum() / spacing**2, 1000, max_points))
    tri = rng.choice(len(f), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    pts = w[:, :1] * a[tri] + w[:, 1:2] * b[tri] + w[:, 2:] * c[tri]
    normals = cross[tri] / np.maximum(np.linalg.norm(cross[tri], axis=1, keepdims=True), 1e-300)
    cols = None
    if colors is not None:
        cc = np.asarray(colors, dtype=np.float64)
        cols = np.round(w[:, :1] * cc[f[tri, 0]] + w[:, 1:2] * cc[f[tri, 1]] + w[:, 2:] * cc[f[tri, 2]]).astype(np.uint8)
    return PointCloud(pts, normals, cols, "model")
