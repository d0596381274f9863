"""Synthetic correspondence sets and feature stand-ins shared by the estimator tests."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from taskpose.features.correspondences import Correspondences
from taskpose.se3 import phi


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def correspondence_set(rng, n_inliers=60, n_outliers=140, size=0.1, noise=0.0005, lrf_noise=0.02):
    """Model keypoints with LRFs, a scene seen through T, correspondences with known inliers.

    Returns a namespace: T (4,4), model / scene Features-like (keypoints, lrf), corr, inlier (M,) bool.
    """
    n_model = n_inliers + n_outliers
    model_pts = rng.uniform(-size / 2, size / 2, size=(n_model, 3))
    model_lrf = np.stack([random_rotation(rng) for _ in range(n_model)])
    T = phi(np.concatenate([rng.uniform(-0.1, 0.1, 2), [rng.uniform(0.4, 0.6)], rng.normal(size=3)]))
    R, t = T[:3, :3], T[:3, 3]
    scene_in = model_pts[:n_inliers] @ R.T + t + rng.normal(scale=noise, size=(n_inliers, 3))
    lrf_in = np.einsum("kij,lj->kil", model_lrf[:n_inliers], R)  # axes rotated with the object
    lrf_in = np.stack([_perturb(m, rng, lrf_noise) for m in lrf_in])
    scene_out = t + rng.uniform(-2 * size, 2 * size, size=(n_outliers, 3))
    lrf_out = np.stack([random_rotation(rng) for _ in range(n_outliers)])
    scene_pts = np.concatenate([scene_in, scene_out])
    scene_lrf = np.concatenate([lrf_in, lrf_out])
    m = n_model
    model_idx = np.concatenate([np.arange(n_inliers), rng.integers(0, n_model, n_outliers)])
    distance = np.concatenate([rng.uniform(0.05, 0.3, n_inliers), rng.uniform(0.1, 0.6, n_outliers)])
    ratio = np.concatenate([rng.uniform(0.3, 0.8, n_inliers), rng.uniform(0.6, 1.0, n_outliers)])
    order = rng.permutation(m)  # correspondence i is built item order[i]; scene keypoint b is item b
    corr = Correspondences(order, model_idx[order], distance[order], ratio[order])
    inlier = np.concatenate([np.ones(n_inliers, bool), np.zeros(n_outliers, bool)])[order]
    scene_pts_p, scene_lrf_p = scene_pts, scene_lrf
    model = SimpleNamespace(keypoints=model_pts, lrf=model_lrf, normals=None, descriptors=None)
    scene = SimpleNamespace(keypoints=scene_pts_p, lrf=scene_lrf_p, normals=None, descriptors=None)
    return SimpleNamespace(T=T, model=model, scene=scene, corr=corr, inlier=inlier,
                           src=model_pts[corr.model], dst=scene_pts_p[corr.scene], size=size)


def _perturb(lrf, rng, sigma):
    from scipy.spatial.transform import Rotation
    dR = Rotation.from_rotvec(rng.normal(scale=sigma, size=3)).as_matrix()
    return lrf @ dR.T


def adc(T_est, T_gt, points) -> float:
    """Average distance of corresponding model points (ADC / ADD), metres."""
    a = points @ T_est[:3, :3].T + T_est[:3, 3]
    b = points @ T_gt[:3, :3].T + T_gt[:3, 3]
    return float(np.linalg.norm(a - b, axis=1).mean())
