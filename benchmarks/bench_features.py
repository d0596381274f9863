"""Feature-stage timings: normals, SHOT, matching, against Open3D FPFH in the same run.

1. Speed: a 50k-point smooth surface at ~0.55 points/mm^2 (~170 neighbours per
support at 10 mm, ~700 at 20 mm), 2,000 keypoints.
2. A ~50k-point scene (a view of a part, moved and noisy, on a table plane, ~0.55
points/mm^2) and a ~20k-point model of the part, 2,000 keypoints each, support
radius 10 mm and 20 mm: normals, SHOT, matching, and the share of correct matches,
also for a noisy moved copy of the whole model.

FPFH is computed by Open3D over the whole cloud (it needs every point's SPFH) and
its keypoint rows taken; per keypoint, its time is divided by the 2,000 keypoints.
Timings are the best of 3 runs (FPFH on the scene: 1); the machine is shared, so
they are noisy: compare the ratios.

    .venv/bin/python benchmarks/bench_features.py
"""
from __future__ import annotations

import time

import numpy as np
import trimesh

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose.features import (estimate_normals, keypoint_voxel_for, match, radius_neighbors, shot,
                               uniform_keypoints)
from taskpose.parts import part_mesh
from taskpose.se3 import phi

DENSITY = 0.55e6          # points per m^2
N_KEYPOINTS = 2000
PART = "motor_cap_2"


def best_of(fn, repeat=3):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def fpfh(pts, nrm, radius):
    import open3d as o3d
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.normals = o3d.utility.Vector3dVector(nrm)
    f = o3d.pipelines.registration.compute_fpfh_feature(pcd, o3d.geometry.KDTreeSearchParamRadius(radius))
    return np.asarray(f.data).T.copy()


def make_clouds(seed=0):
    """Model (full surface), a view of it on a table, and a noisy moved copy of the full surface.

    The view keeps the part's faces turned to the sensor at the origin (back-face
    culling; self-occlusion ignored) and the table around the part's footprint.
    """
    rng = np.random.default_rng(seed)
    mesh = part_mesh(PART)
    n_model = int(round(mesh.area * DENSITY))
    model, _ = trimesh.sample.sample_surface(mesh, n_model, seed=seed)
    T = phi([0.02, -0.01, 0.45, 0.4, -0.3, 1.2])
    part, faces = trimesh.sample.sample_surface(mesh, n_model, seed=seed + 1)
    noisy = part + rng.normal(0, 0.0003, part.shape)
    copy = noisy @ T[:3, :3].T + T[:3, 3]
    facing = ((mesh.face_normals[faces] @ T[:3, :3].T) * -copy).sum(axis=1) > 0
    view = copy[facing]
    n_table = 50000 - len(view)
    lo, hi = mesh.bounds[0, :2], mesh.bounds[1, :2]
    side = np.sqrt(n_table / DENSITY + np.prod(hi - lo))
    local = np.c_[rng.uniform(-side / 2, side / 2, (2 * n_table, 2)), np.full(2 * n_table, mesh.bounds[0, 2] - 0.001)]
    under = ((local[:, :2] > lo) & (local[:, :2] < hi)).all(axis=1)
    local = local[~under][:n_table]
    local[:, 2] += rng.normal(0, 0.0003, len(local))
    table = local @ T[:3, :3].T + T[:3, 3]
    scene = np.r_[view, table]
    is_part = np.r_[np.ones(len(view), bool), np.zeros(len(table), bool)]
    return model, scene, is_part, copy, T


def smooth_surface(n=50000, seed=0):
    """The issue's speed case: a 50k-point smooth surface at ~0.55 points/mm^2, exact normals."""
    rng = np.random.default_rng(seed)
    side = np.sqrt(n / DENSITY)
    xy = rng.uniform(0, side, (n, 2))
    z = 0.01 * np.sin(40 * xy[:, 0]) * np.cos(30 * xy[:, 1])
    nrm = np.c_[-0.4 * np.cos(40 * xy[:, 0]) * np.cos(30 * xy[:, 1]),
                0.3 * np.sin(40 * xy[:, 0]) * np.sin(30 * xy[:, 1]), np.ones(n)]
    return np.c_[xy, z], nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def bench_speed():
    pts, nrm = smooth_surface()
    keys = np.sort(np.random.default_rng(3).choice(len(pts), N_KEYPOINTS, replace=False))
    shot(pts, nrm, keys[:10], 0.01)     # load the compiled kernels
    print(f"\n1. speed: {len(pts)} points on a smooth surface, {N_KEYPOINTS} random keypoints")
    print(f"{'radius':>7} {'nbrs':>6} {'SHOT s':>8} {'kp/s':>8} {'us/kp':>7} {'FPFH s':>8} {'us/kp':>7} "
          f"{'SHOT/FPFH':>9}")
    for radius in (0.010, 0.020):
        indptr, _ = radius_neighbors(pts, pts[keys], radius)
        t_shot, _ = best_of(lambda: shot(pts, nrm, keys, radius))
        t_fpfh, _ = best_of(lambda: fpfh(pts, nrm, radius))
        print(f"{radius * 1000:5.0f}mm {np.diff(indptr).mean():6.0f} {t_shot:8.3f} {len(keys) / t_shot:8.0f} "
              f"{1e6 * t_shot / len(keys):7.0f} {t_fpfh:8.3f} {1e6 * t_fpfh / len(keys):7.0f} {t_shot / t_fpfh:9.3f}")


def correct_share(corr, scene, sk, model, mk, is_part, T, radius):
    """Share of the part's scene keypoints whose match lies within R/4 of the truth, and the best possible."""
    on = is_part[sk[corr.scene]]
    truth = (scene[sk[corr.scene]] - T[:3, 3]) @ T[:3, :3]
    ok = np.linalg.norm(truth - model[mk[corr.model]], axis=1) < radius / 4
    best = np.linalg.norm(truth[:, None, :] - model[mk][None, :, :], axis=2).min(axis=1) < radius / 4
    return ok[on].mean(), best[on].mean()


def bench_scene_model():
    model, scene, is_part, copy, T = make_clouds()
    print(f"\n2. scene {len(scene)} points (a view of the part, moved, 0.3 mm noise, on a table), model {len(model)} "
          f"points ({PART}), {N_KEYPOINTS} keypoints each (uniform sampling); and a noisy moved copy of the model")
    t_sn, sn = best_of(lambda: estimate_normals(scene, k=16, viewpoint=np.zeros(3)))
    t_mn, mn = best_of(lambda: estimate_normals(model, k=16, outward=True))
    cn = estimate_normals(copy, k=16, outward=True)
    print(f"normals (k=16): scene {t_sn:.3f} s (towards the viewpoint), model {t_mn:.3f} s (outward, MST propagation)")
    sk = uniform_keypoints(scene, keypoint_voxel_for(scene, N_KEYPOINTS))
    mk = uniform_keypoints(model, keypoint_voxel_for(model, N_KEYPOINTS))
    ck = uniform_keypoints(copy, keypoint_voxel_for(copy, N_KEYPOINTS))
    print(f"{'radius':>7} {'nbrs':>6} {'SHOT s':>8} {'FPFH s':>8} {'SHOT/FPFH':>9} {'match s':>8} "
          f"{'FPFH match s':>12} | correct: {'view SHOT':>9} {'FPFH':>6} {'best':>5} | {'copy SHOT':>9} {'FPFH':>6} "
          f"{'best':>5}")
    for radius in (0.010, 0.020):
        indptr, _ = radius_neighbors(scene, scene[sk], radius)
        t_shot, sd = best_of(lambda: shot(scene, sn, sk, radius))
        md = shot(model, mn, mk, radius)
        cd = shot(copy, cn, ck, radius)
        t_fpfh, sf = best_of(lambda: fpfh(scene, sn, radius), repeat=1)
        mf = fpfh(model, mn, radius)[mk]
        cf = fpfh(copy, cn, radius)[ck]
        sf = sf[sk]
        t_match, c = best_of(lambda: match(sd, md))
        t_fmatch, cfm = best_of(lambda: match(sf, mf))
        view = [correct_share(x, scene, sk, model, mk, is_part, T, radius) for x in (c, cfm)]
        every = np.ones(len(copy), bool)
        whole = [correct_share(match(a, b), copy, ck, model, mk, every, T, radius) for a, b in ((cd, md), (cf, mf))]
        print(f"{radius * 1000:5.0f}mm {np.diff(indptr).mean():6.0f} {t_shot:8.3f} {t_fpfh:8.3f} "
              f"{t_shot / t_fpfh:9.3f} {t_match:8.3f} {t_fmatch:12.3f} |          {view[0][0]:9.3f} {view[1][0]:6.3f} "
              f"{view[0][1]:5.2f} | {whole[0][0]:9.3f} {whole[1][0]:6.3f} {whole[0][1]:5.2f}")
    print("'correct' = share of the part's scene keypoints whose nearest model descriptor (L2) lies within R/4 of "
          "the true position; 'best' = share with any model keypoint that close.")


def main():
    import open3d  # noqa: F401  (import time kept out of the timings)

    bench_speed()
    bench_scene_model()
    print("\nSHOT times include the neighbour search (numba grid, all cores); FPFH is Open3D over the whole cloud, "
          "per keypoint = total / keypoints.")
    print("Reference (issue): PCL SHOTEstimation single-threaded 66 / 233 us per keypoint at 10 / 20 mm.")


if __name__ == "__main__":
    main()
