"""The pinhole camera of a dataset image, and depth <-> point cloud.

BOP's convention: ``cam_K`` is the 3x3 intrinsics, ``depth_scale`` the
millimetres per unit of the depth PNG, depth is the z coordinate (not the
ray length) in the camera (sensor) frame: x right, y down, z forward.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Camera", "D415_848x480", "depth_to_points", "project"]


@dataclass(frozen=True)
class Camera:
    """Intrinsics of one image.

    Attributes
    ----------
    K : (3, 3) float64, pixels
    depth_scale : float, millimetres per unit of the stored depth image
    width, height : int, pixels
    """

    K: np.ndarray
    depth_scale: float = 1.0
    width: int = 0
    height: int = 0

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view, degrees."""
        return float(np.degrees(2 * np.arctan2(self.width / 2.0, self.K[0, 0])))


def D415_848x480(depth_scale: float = 0.1) -> Camera:
    """A RealSense D415 depth stream at its native 848x480 mode.

    The D415's depth field of view is about 65 x 40 degrees (Intel's
    datasheet); fx = 424 / tan(32.5 deg) = 665.5 px. The principal point is
    slightly off-centre, as on a real unit.
    """
    K = np.array([[665.5, 0.0, 423.2], [0.0, 665.5, 239.1], [0.0, 0.0, 1.0]])
    return Camera(K=K, depth_scale=float(depth_scale), width=848, height=480)


def depth_to_points(depth, K, mask=None):
    """Back-project a depth image into sensor-frame points.

    Parameters
    ----------
    depth : (H, W) float, metres (0 = no measurement)
    K : (3, 3) float
    mask : (H, W) bool or None, pixels to keep (in addition to depth > 0)

    Returns
    -------
    points : (N, 3) float64, metres, sensor frame
    index : (N, 2) int, (row, column) of each point
    """
    depth = np.asarray(depth, dtype=np.float64)
    valid = depth > 0
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    rows, cols = np.nonzero(valid)
    z = depth[rows, cols]
    x = (cols - K[0, 2]) * z / K[0, 0]
    y = (rows - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1), np.stack([rows, cols], axis=1)


def project(points, K):
    """Pixel coordinates (u, v) of sensor-frame points: (N, 3) metres -> (N, 2) pixels."""
    p = np.asarray(points, dtype=np.float64)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * p[:, 0] / z + K[0, 2]
        v = K[1, 1] * p[:, 1] / z + K[1, 2]
    return np.stack([u, v], axis=1)
