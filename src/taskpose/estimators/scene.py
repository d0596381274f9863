"""Scene preparation before pose estimation: remove the support plane, far range, voxel-thin.

The robot cell's standard preprocessing of a depth image, applied to every
method by ``run_estimation`` (``scene_prep="table"``, the default) and
switched off with ``scene_prep="none"`` (the raw cloud of the whole image):

1. drop points beyond the working range (``max_range`` from the sensor);
2. fit the dominant plane, the table, by RANSAC (Open3D ``segment_plane`` on a
   random subsample, then a least-squares refit on all its inliers) and remove
   everything on the far side of it and within a thin height band above it;
3. voxel-downsample what remains (centroid per voxel, colours averaged).

Why: the point-cloud pipelines the paper's methods come from segment the
support plane before recognition (PCL's correspondence-grouping and
global-hypothesis-verification tutorials, Aldoma et al. 2012, "Point Cloud
Library: three-dimensional object recognition and 6 DoF pose estimation",
IEEE RAM: "dominant plane segmentation"), and the paper's test clouds show the
objects on the table, whose points otherwise make up 70-95 % of every image
and drown the parts' descriptors. This is not detection: the target is not
separated from the other parts, distractors and occluders on the table, so the
estimators still search the whole image for it (detection stays out of scope,
as in the paper).

The height band grows with the measured depth noise of the table, which for a
stereo sensor grows with the square of the range: ``band(z) = clip(noise_k x
s0 x z^2, band, band_max)``, with ``s0`` the robust scale (1.4826 MAD) of the
plane residuals divided by ``z^2``. On noise-free data it is ``band``
(1.5 mm): a 3 mm plate keeps its top face. ``band_max`` (4 mm) stays below the
thinnest built-in part (the faceplate, 10 mm), so no part loses its top.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..cloud import PointCloud
from ..errors import InputError

__all__ = ["SCENE_PREPS", "DEFAULT_SCENE_PREP", "PreparedScene", "fit_support_plane", "prepare_scene",
           "plane_distance"]

SCENE_PREPS = ("table", "none")
DEFAULT_SCENE_PREP = "table"


@dataclass(frozen=True)
class PreparedScene:
    """The result of ``prepare_scene``.

    Attributes
    ----------
    cloud : PointCloud, sensor frame, metres (what the estimators see)
    plane : (4,) float64 or None, ``(a, b, c, d)`` with unit normal, ``n . x + d > 0``
        on the sensor's side (None when no plane was removed)
    stats : dict, point counts per step and the band used (metres)
    """

    cloud: PointCloud
    plane: np.ndarray | None = None
    stats: dict = field(default_factory=dict)


def plane_distance(points, plane) -> np.ndarray:
    """Signed distances (metres) of ``points (N,3)`` to ``plane (4,)``; positive on the sensor's side."""
    plane = np.asarray(plane, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ plane[:3] + plane[3]


def _orient(plane) -> np.ndarray:
    """Unit normal, sign chosen so that the sensor (the origin) is on the positive side."""
    plane = np.asarray(plane, dtype=np.float64)
    plane = plane / np.linalg.norm(plane[:3])
    return -plane if plane[3] < 0 else plane


def fit_support_plane(points, *, distance: float = 0.003, iterations: int = 300, sample_points: int = 30000,
                      seed: int | None = 0):
    """The dominant plane of a cloud by RANSAC, refit by least squares on its inliers.

    Open3D ``segment_plane`` (Fischler & Bolles 1981 with 3-point hypotheses)
    on at most ``sample_points`` random points (the plane has most of the
    image's points, so a subsample finds it as well, at a fraction of the cost), then
    the total-least-squares plane (SVD) of every point within ``distance``, and
    once more of those within ``distance / 2``.

    Parameters
    ----------
    points : (N, 3) float, metres, N >= 3
    distance : RANSAC inlier distance, metres
    iterations : RANSAC hypotheses
    sample_points : points given to RANSAC
    seed : int or None, seed of the subsample and of Open3D's RANSAC

    Returns
    -------
    plane : (4,) float64, unit normal, sensor (origin) on the positive side
    inliers : (N,) bool, points within ``distance`` of the refit plane
    """
    import open3d as o3d

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3:
        raise InputError(f"need (N, 3) points with N >= 3, got shape {pts.shape}", field="points")
    rng = np.random.default_rng(seed)
    sub = pts if len(pts) <= sample_points else pts[rng.choice(len(pts), int(sample_points), replace=False)]
    if seed is not None:
        o3d.utility.random.seed(int(seed))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sub))
    plane, _ = pc.segment_plane(float(distance), 3, int(iterations))
    plane = _orient(plane)
    # two refits, the second on the points within distance / 2: thin parts lying within
    # the RANSAC distance (a 3 mm plate) would otherwise lift the plane
    for tol in (distance, 0.5 * distance):
        near = np.abs(plane_distance(pts, plane)) <= tol
        if near.sum() < 3:
            break
        q = pts[near]
        c = q.mean(axis=0)
        _, v = np.linalg.eigh(np.cov((q - c).T))  # smallest eigenvector of the scatter = SVD normal
        n = v[:, 0]
        plane = _orient(np.append(n, -n @ c))
    inliers = np.abs(plane_distance(pts, plane)) <= distance
    return plane, inliers


def _voxel_thin(cloud: PointCloud, voxel: float) -> PointCloud:
    """Centroid per voxel of points (and the mean of normals and colours)."""
    if not voxel or len(cloud) == 0:
        return cloud
    pts = cloud.points
    ijk = np.floor(pts / voxel).astype(np.int64)
    ijk -= ijk.min(axis=0)
    span = ijk.max(axis=0) + 1
    keys = (ijk[:, 0] * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]  # one integer per voxel
    _, labels, counts = np.unique(keys, return_inverse=True, return_counts=True)

    def mean(values):
        sums = np.zeros((len(counts), values.shape[1]))
        np.add.at(sums, labels, values)
        return sums / counts[:, None]

    nrm = None
    if cloud.normals is not None:
        nrm = mean(cloud.normals)
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    col = None
    if cloud.colors is not None:
        col = np.clip(np.round(mean(cloud.colors.astype(np.float64))), 0, 255).astype(np.uint8)
    return PointCloud(mean(pts), nrm, col, cloud.frame)


def prepare_scene(cloud: PointCloud, mode: str = DEFAULT_SCENE_PREP, *, plane_from: PointCloud | None = None,
                  max_range: float | None = 1.0, plane_distance_m: float = 0.003, band: float = 0.0015,
                  band_max: float = 0.004, noise_k: float = 3.0, voxel: float | None = 0.001,
                  min_plane_fraction: float = 0.25, seed: int | None = 0) -> PreparedScene:
    """The scene the estimators see: working range, support plane removed, voxel-thinned.

    Parameters
    ----------
    cloud : PointCloud, sensor frame, metres (the whole image or a crop of it)
    mode : "table" (the default preparation) or "none" (``cloud`` unchanged)
    plane_from : PointCloud, optional; fit the plane on this cloud instead (the whole
        image when ``cloud`` is a crop to a mask, whose plane would be a face of the part)
    max_range : float or None, metres; points farther from the sensor are dropped (the
        benchmark's cameras are 0.3-0.8 m from the target, its parts at most 0.9 m away)
    plane_distance_m : RANSAC inlier distance of the plane fit, metres
    band : minimum height above the plane removed with it, metres
    band_max : maximum height band, metres (below the thinnest part's height)
    noise_k : the band in robust standard deviations of the table's depth noise
    voxel : float or None, metres; voxel of the final thinning (None or 0: none)
    min_plane_fraction : the plane is removed only when it holds at least this share of
        the points in range (the table is 60-95 % of the benchmark's images), so a
        scene without a dominant plane is left whole. A crop to one part, whose largest
        plane may be a face of it, needs ``plane_from`` (the whole image) or "none".
    seed : int or None, seed of the plane RANSAC

    Returns
    -------
    PreparedScene
    """
    if mode not in SCENE_PREPS:
        raise InputError(f"unknown scene preparation {mode!r}; available: {', '.join(SCENE_PREPS)}",
                         field="scene_prep")
    if mode == "none":
        return PreparedScene(cloud, None, {"n_input": len(cloud), "n_output": len(cloud)})
    stats = {"n_input": len(cloud)}
    pts = cloud.points
    keep = np.isfinite(pts).all(axis=1) & (np.abs(pts).sum(axis=1) > 0)
    if max_range is not None:
        keep &= np.linalg.norm(pts, axis=1) <= max_range
    cloud = cloud.select(keep)
    stats["n_in_range"] = len(cloud)
    source = cloud if plane_from is None else plane_from
    src = source.points
    src_ok = np.isfinite(src).all(axis=1) & (np.abs(src).sum(axis=1) > 0)
    if max_range is not None:
        src_ok &= np.linalg.norm(src, axis=1) <= max_range
    src = src[src_ok]
    plane = None
    if len(src) >= 100:
        plane, inliers = fit_support_plane(src, distance=plane_distance_m, seed=seed)
        stats["plane_fraction"] = float(inliers.mean())
        if inliers.mean() < min_plane_fraction:
            plane = None
    if plane is not None:
        # depth noise of the table, scaled to 1 m: stereo noise grows with range^2
        z2 = np.maximum((src[inliers] ** 2).sum(axis=1), 1e-12)
        r = plane_distance(src[inliers], plane) / z2
        s0 = 1.4826 * float(np.median(np.abs(r - np.median(r)))) if len(r) else 0.0
        d = plane_distance(cloud.points, plane)
        height = np.clip(noise_k * s0 * (cloud.points ** 2).sum(axis=1), band, band_max)
        cloud = cloud.select(d > height)
        stats.update(n_plane_inliers=int(inliers.sum()), noise_at_1m=s0,
                     band_min_used=float(height.min()) if len(height) else band,
                     band_max_used=float(height.max()) if len(height) else band)
    stats["n_above_plane"] = len(cloud)
    cloud = _voxel_thin(cloud, voxel)
    stats["n_output"] = len(cloud)
    return PreparedScene(cloud, plane, stats)
