"""Object models as the paper made them: a point cloud fused from many views of an RGB-D sensor.

Paper Sec. 4 (RGB-D dataset): the arm-mounted sensor was moved around each
part, the views were merged with camera poses from the robot's kinematics,
the cloud was cleaned, and its frame aligned with the task's canonical grasp.
Done virtually here: the part's mesh (model frame = grasp frame, see
``taskpose.parts``) is rendered from views spread over the sphere (the part
turned over once, as one would by hand, so the underside is seen too), each
depth image goes through the stereo noise model, the back-projected points
are moved into the model frame with slightly wrong "kinematic" poses, then
merged on a voxel grid (centroid and mean colour per voxel, 0.5-1 mm, the
paper's resolution), cleaned of statistical outliers and given normals.
"""
from __future__ import annotations

import numpy as np

from ..cloud import PointCloud
from .camera import Camera, D415_848x480, depth_to_points
from .noise import StereoNoise, apply_noise
from .render import Renderer, SceneObject

__all__ = ["fibonacci_directions", "voxel_merge", "reconstruct_model", "crop_camera", "discrete_symmetries"]


def fibonacci_directions(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (golden-angle spiral)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = k * np.pi * (3 - np.sqrt(5))
    r = np.sqrt(1 - z**2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def crop_camera(camera: Camera, window) -> Camera:
    """The camera restricted to the pixel window (u0, v0, u1, v1): same rays, fewer pixels."""
    u0, v0, u1, v1 = (int(x) for x in window)
    K = camera.K.copy()
    K[0, 2] -= u0
    K[1, 2] -= v0
    return Camera(K, camera.depth_scale, u1 - u0, v1 - v0)


def voxel_merge(points, colors=None, view_dirs=None, voxel: float = 1e-3):
    """Merge points on a voxel grid: the centroid (and mean colour, mean view direction) per voxel.

    Parameters
    ----------
    points : (N, 3) float, metres
    colors : (N, 3) uint8 or None
    view_dirs : (N, 3) float or None, unit vectors from each point towards its camera
    voxel : float, metres

    Returns
    -------
    points (M, 3), colors (M, 3) uint8 or None, view_dirs (M, 3) or None
    """
    p = np.asarray(points, dtype=np.float64)
    keys = np.floor(p / voxel).astype(np.int64)
    keys -= keys.min(0)
    span = keys.max(0) + 1
    flat = keys[:, 0] + span[0] * (keys[:, 1] + span[1] * keys[:, 2])  # one integer per voxel: a 1-D unique
    _, inv, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    m = len(counts)

    def mean(x):
        return np.stack([np.bincount(inv, x[:, j], minlength=m) for j in range(x.shape[1])], 1) / counts[:, None]

    out_c = None if colors is None else np.round(mean(np.asarray(colors, dtype=np.float64))).astype(np.uint8)
    out_v = None
    if view_dirs is not None:
        out_v = mean(np.asarray(view_dirs, dtype=np.float64))
        out_v /= np.maximum(np.linalg.norm(out_v, axis=1, keepdims=True), 1e-12)
    return mean(p), out_c, out_v


def _small_rotation(rng, sigma):
    import cv2

    R, _ = cv2.Rodrigues(rng.normal(0, sigma, 3))
    return R


def reconstruct_model(mesh, color, *, rng=None, n_views: int = 48, distance: float = 0.35,
                      camera: Camera | None = None, voxel: float = 1e-3, noise: StereoNoise = StereoNoise(),
                      kinematic_sigma=(2e-4, 5e-4), outlier_std: float = 2.5) -> PointCloud:
    """Fuse noisy rendered views of a part into one coloured point cloud in its model frame.

    Parameters
    ----------
    mesh : trimesh.Trimesh, metres, model frame
    color : (3,) uint8 albedo
    rng : numpy Generator, int or None
    n_views : number of views, spread over the sphere
    distance : m, camera to part centre
    camera : Camera (default: D415 848x480 with 0.1 mm depth units)
    voxel : m, merge resolution (paper: 0.5-1 mm)
    noise : StereoNoise of each view
    kinematic_sigma : (m, rad) standard deviations of the per-view pose error of the arm
    outlier_std : statistical outlier removal threshold (Open3D; 20 neighbours); 0 disables it

    Returns
    -------
    PointCloud (metres, frame "model") with normals (outward, from the views) and colours
    """
    import open3d as o3d

    from .scenes import look_at

    rng = np.random.default_rng(rng)
    camera = camera or D415_848x480()
    center = 0.5 * (np.asarray(mesh.bounds[0]) + np.asarray(mesh.bounds[1]))
    renderer = Renderer([SceneObject(mesh, np.eye(4), np.asarray(color), 1, "part")])
    pts, cols, dirs = [], [], []
    for d in fibonacci_directions(n_views):
        eye = center + distance * d
        T = look_at(eye, center, up=(0, 0, 1) if abs(d[2]) < 0.95 else (0, 1, 0),
                    roll=rng.uniform(-np.pi, np.pi))
        window = renderer.window(0, camera, T, margin=2)
        if window is None:
            continue
        cam = crop_camera(camera, window)
        out = renderer.render(cam, T, rng=rng)
        depth = apply_noise(out.depth, out.cos_incidence, cam, rng, noise)
        p_s, idx = depth_to_points(depth, cam.K)
        # The arm reports the camera pose with a small error: the views misalign slightly.
        T_err = T.copy()
        T_err[:3, :3] = T[:3, :3] @ _small_rotation(rng, kinematic_sigma[1])
        T_err[:3, 3] += rng.normal(0, kinematic_sigma[0], 3)
        p_m = p_s @ T_err[:3, :3].T + T_err[:3, 3]
        pts.append(p_m)
        cols.append(out.rgb[idx[:, 0], idx[:, 1]])
        v = eye - p_m
        dirs.append(v / np.linalg.norm(v, axis=1, keepdims=True))
    p, c, v = voxel_merge(np.concatenate(pts), np.concatenate(cols), np.concatenate(dirs), voxel)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    keep = np.arange(len(p))
    if outlier_std > 0:
        _, keep = pc.remove_statistical_outlier(nb_neighbors=20, std_ratio=outlier_std)
        keep = np.asarray(keep)
        pc = pc.select_by_index(keep)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * voxel, max_nn=30))
    n = np.asarray(pc.normals)
    n *= np.where((n * v[keep]).sum(1) < 0, -1.0, 1.0)[:, None]  # towards the cameras that saw the point
    return PointCloud(p[keep], n, c[keep], "model")


def discrete_symmetries(mesh, tol: float = 2e-4, orders=(2, 3, 4, 6), spacing: float = 2e-3) -> np.ndarray:
    """Rotational symmetries of a mesh about its bounding-box axes (BOP's ``symmetries_discrete``).

    A rotation S by 2 pi k / n (n in ``orders``) about a line parallel to the
    model's x, y or z axis through the bounding-box centre is a symmetry when
    every point sampled on the surface, moved by S, lies within ``tol`` of the
    surface (the maximum surface distance, an exact test for an isometry of a
    closed surface up to the sampling). The accepted rotations are closed
    under composition (the group they generate), identity excluded.

    Parameters
    ----------
    mesh : trimesh.Trimesh, metres, model frame
    tol : m; the default 0.2 mm keeps exact symmetries and rejects millimetre
        features (an anti-rotation hole) that make a part asymmetric

    Returns
    -------
    (S, 4, 4) float64, metres
    """
    import open3d as o3d

    from .surface import sample_mesh_cloud

    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    pts = sample_mesh_cloud(v, f, spacing=spacing, seed=0, max_points=50_000).points
    center = 0.5 * (v.min(0) + v.max(0))

    def about(axis, angle):
        import cv2

        R, _ = cv2.Rodrigues(np.asarray(axis, dtype=np.float64) * angle)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, center - R @ center
        return T

    coarse = pts[np.random.default_rng(0).choice(len(pts), min(len(pts), 2000), replace=False)]

    def is_symmetry(T):
        for p in (coarse, pts):  # most candidates fail on a few points already
            moved = p @ T[:3, :3].T + T[:3, 3]
            if float(scene.compute_distance(o3d.core.Tensor(moved.astype(np.float32))).numpy().max()) > tol:
                return False
        return True

    found = []
    for axis in np.eye(3):
        for n in orders:
            for k in range(1, n):
                T = about(axis, 2 * np.pi * k / n)
                if not any(np.allclose(T, S, atol=1e-9) for S in found) and is_symmetry(T):
                    found.append(T)
    # Close under composition.
    group = [np.eye(4)] + found
    grew = True
    while grew:
        grew = False
        for A in list(group):
            for B in list(group):
                C = A @ B
                if not any(np.allclose(C, G, atol=1e-6) for G in group):
                    group.append(C)
                    grew = True
    return np.asarray(group[1:], dtype=np.float64).reshape(-1, 4, 4)
