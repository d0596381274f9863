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
    lrf_in = np.stack([_perturb(m, rng, lrf_noise) for m in lrf_in]) if n_inliers else lrf_in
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


# ------------------------------------------------------------------ synthetic depth scenes
K_DEFAULT = np.array([[600.0, 0, 320.0], [0, 600.0, 240.0], [0, 0, 1]])


def model_cloud(name="motor_cap_1", spacing=0.001, seed=0):
    """The part as an oriented point cloud in the model frame (about one point per spacing^2)."""
    import trimesh

    from taskpose.cloud import PointCloud
    from taskpose.parts import part_mesh

    mesh = part_mesh(name)
    n = int(mesh.area / spacing ** 2)
    pts, face = trimesh.sample.sample_surface_even(mesh, n, seed=seed)
    return PointCloud(pts, mesh.face_normals[face], None, "model"), mesh


def random_pose(rng, distance=0.45, upright=False):
    """A pose of the model in the sensor frame in front of the camera."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(rng.normal(size=3) * (0.6 if upright else 3.0)).as_matrix()
    if upright:  # model +z roughly towards the camera (-z of the sensor)
        R = R @ np.diag([1.0, -1.0, -1.0])
    t = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), distance + rng.uniform(-0.05, 0.05)])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def render_scene(mesh, T_sensor_model, rng, *, K=K_DEFAULT, width=640, height=480, noise=0.0005,
                 table=False, distractor=None, T_distractor=None, crop=True):
    """Ray-cast a depth image of the mesh at the pose; return the scene PointCloud (sensor frame, metres).

    table : add a plane behind the object (a table seen from above)
    crop : keep only pixels within a window around the object (faster tests)
    """
    import open3d as o3d

    from taskpose.cloud import PointCloud

    scene = o3d.t.geometry.RaycastingScene()
    meshes = [(mesh, T_sensor_model)]
    if distractor is not None:
        meshes.append((distractor, T_distractor))
    for m, T in meshes:
        v = (np.asarray(m.vertices) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
        scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(np.asarray(m.faces, dtype=np.uint32)))
    if table:
        z = T_sensor_model[2, 3] + 0.06
        s = 1.0
        v = np.array([[-s, -s, z], [s, -s, z], [s, s, z], [-s, s, z]], np.float32)
        scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)))
    rays = scene.create_rays_pinhole(o3d.core.Tensor(K), o3d.core.Tensor(np.eye(4)), width, height)
    hit = scene.cast_rays(rays)
    t = hit["t_hit"].numpy()
    dirs = rays.numpy()[..., 3:]
    depth = t * dirs[..., 2]
    depth[~np.isfinite(depth)] = 0.0
    depth = np.where(depth > 0, depth + rng.normal(scale=noise, size=depth.shape), 0.0)
    if crop:
        c = K @ T_sensor_model[:3, 3]
        u, v = c[:2] / c[2]
        half = int(0.12 * K[0, 0] / T_sensor_model[2, 3]) + 10
        win = np.zeros_like(depth, dtype=bool)
        win[max(0, int(v) - half):int(v) + half, max(0, int(u) - half):int(u) + half] = True
        depth[~win] = 0.0
    vv, uu = np.nonzero(depth > 0)
    z = depth[vv, uu]
    pts = np.stack([(uu - K[0, 2]) * z / K[0, 0], (vv - K[1, 2]) * z / K[1, 1], z], axis=1)
    return PointCloud(pts, None, None, "sensor"), depth


def fused_model_cloud(mesh, n_views=24, distance=0.45, seed=0, voxel=0.001):
    """The part as a depth sensor reconstructs it: points seen from the upper hemisphere, model frame.

    Like a fused scan (the paper's models), it holds only surfaces a camera sees,
    so its descriptors resemble those of a scene.
    """
    from scipy.spatial.transform import Rotation

    from taskpose.cloud import PointCloud
    from taskpose.features import voxel_downsample

    rng = np.random.default_rng(seed)
    parts = []
    golden = np.pi * (3 - np.sqrt(5))
    for i in range(n_views):
        z = 1 - (i + 0.5) / n_views            # elevation: upper hemisphere, cos in (0, 1]
        az = i * golden
        view = np.array([np.sqrt(1 - z * z) * np.cos(az), np.sqrt(1 - z * z) * np.sin(az), z])
        # camera at distance along view, looking at the origin
        fwd = -view
        up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        x = np.cross(fwd, up)
        x /= np.linalg.norm(x)
        y = np.cross(fwd, x)
        R_model_sensor = np.stack([x, y, fwd], axis=1)
        T_model_sensor = np.eye(4)
        T_model_sensor[:3, :3], T_model_sensor[:3, 3] = R_model_sensor, view * distance
        T_sensor_model = np.linalg.inv(T_model_sensor)
        cloud, _ = render_scene(mesh, T_sensor_model, rng, noise=0.0, crop=False)
        parts.append(cloud.points @ R_model_sensor.T + T_model_sensor[:3, 3])
    pts = voxel_downsample(np.concatenate(parts), voxel)
    return PointCloud(pts, None, None, "model")


def freeform_mesh(seed=0, size=0.1):
    """An asymmetric, curved test object (a sphere with low-frequency bumps), ``size`` across, metres.

    SHOT's local frames are ill-defined on planes, so the methods are tested on
    curved surfaces where the descriptors are informative.
    """
    import trimesh

    rng = np.random.default_rng(seed)
    m = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    v = m.vertices
    r = np.ones(len(v))
    for _ in range(8):
        c = rng.normal(size=3)
        c /= np.linalg.norm(c)
        r += rng.uniform(0.1, 0.3) * np.exp(-((v - c) ** 2).sum(1) / rng.uniform(0.05, 0.3))
    v = v * r[:, None] * np.array([1.0, 0.75, 0.55])
    v *= size / np.ptp(v, axis=0).max()
    return trimesh.Trimesh(v, m.faces, process=False)


def adi(T_est, T_gt, points) -> float:
    """Average closest-point distance (ADI, Hinterstoisser et al. 2012), metres: symmetry-agnostic."""
    from scipy.spatial import cKDTree

    a = points @ T_est[:3, :3].T + T_est[:3, 3]
    b = points @ T_gt[:3, :3].T + T_gt[:3, 3]
    return float(cKDTree(b).query(a)[0].mean())
