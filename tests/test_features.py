"""Voxel grid, keypoints, normals, matching and the describe_cloud pipeline."""
import numpy as np
import pytest
import trimesh

from taskpose.cloud import PointCloud
from taskpose.errors import InputError
from taskpose.features import (Correspondences, default_support_radius, describe_cloud, estimate_normals,
                               keypoint_voxel_for, load_features, match, nearest_two, shot, uniform_keypoints,
                               voxel_downsample)
from taskpose.se3 import phi


# ---------------------------------------------------------------- voxel grid

def test_voxel_downsample_against_loop():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.01, 0.02, (3000, 3))
    v = 0.004
    got = voxel_downsample(pts, v)
    cells = {}
    for p in pts:
        cells.setdefault(tuple(np.floor(p / v).astype(int)), []).append(p)
    want = np.array([np.mean(cells[c], axis=0) for c in sorted(cells)])
    np.testing.assert_allclose(got, want, atol=1e-15)
    # Independent of input order.
    np.testing.assert_allclose(voxel_downsample(pts[rng.permutation(3000)], v), got, atol=1e-15)


def test_uniform_keypoints_nearest_to_voxel_centre():
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 0.03, (2000, 3))
    v = 0.005
    keys = uniform_keypoints(pts, v)
    cells = np.floor(pts / v).astype(int)
    assert len(keys) == len(np.unique(cells, axis=0))
    for k in keys[:50]:
        same = np.flatnonzero((cells == cells[k]).all(axis=1))
        centre = (cells[k] + 0.5) * v
        assert k == same[np.argmin(np.linalg.norm(pts[same] - centre, axis=1))]


@pytest.mark.parametrize("fn", [voxel_downsample, uniform_keypoints])
def test_voxel_bad_input(fn):
    with pytest.raises(InputError, match="voxel"):
        fn(np.zeros((3, 3)), 0.0)
    with pytest.raises(InputError, match="points"):
        fn(np.zeros((0, 3)), 0.001)
    with pytest.raises(InputError, match="points"):
        fn(np.array([[0.0, np.nan, 0.0]]), 0.001)


# ---------------------------------------------------------------- normals

def test_normals_of_a_plane_face_the_viewpoint():
    rng = np.random.default_rng(2)
    pts = np.c_[rng.uniform(-0.05, 0.05, (2000, 2)), np.full(2000, 0.5)]
    n = estimate_normals(pts, k=12, viewpoint=[0, 0, 0])
    np.testing.assert_allclose(n, np.tile([0, 0, -1.0], (2000, 1)), atol=1e-9)
    n = estimate_normals(pts, radius=0.01, viewpoint=[0, 0, 1])
    assert (n[:, 2] > 0.999999).all()


def test_outward_normals_of_a_closed_non_convex_model():
    box = trimesh.creation.box((0.06, 0.04, 0.02))
    mesh = box.difference(trimesh.creation.cylinder(radius=0.008, height=0.03))
    pts, faces = trimesh.sample.sample_surface(mesh, 8000, seed=3)
    n = estimate_normals(pts, k=16, outward=True)
    agree = (n * mesh.face_normals[faces]).sum(axis=1) > 0
    assert agree.mean() > 0.99      # the hole's wall included: the centroid rule would fail there


def test_normals_bad_input():
    with pytest.raises(InputError, match="viewpoint"):
        estimate_normals(np.random.default_rng(0).normal(size=(20, 3)), viewpoint=[0, 0, 0], outward=True)
    with pytest.raises(InputError, match="'k'"):
        estimate_normals(np.zeros((20, 3)), k=2)
    with pytest.raises(InputError, match="radius"):
        estimate_normals(np.zeros((20, 3)), radius=-1.0)


# ---------------------------------------------------------------- matching

def test_nearest_two_against_brute_force():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(300, 40)), rng.normal(size=(500, 40))
    idx, dist = nearest_two(a, b, block=64)
    full = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    order = np.argsort(full, axis=1)[:, :2]
    np.testing.assert_array_equal(idx, order)
    np.testing.assert_allclose(dist, np.take_along_axis(full, order, axis=1), rtol=1e-12)


def test_match_skips_nan_rows_and_reports_ratio():
    rng = np.random.default_rng(5)
    model = rng.normal(size=(50, 8))
    scene = model[[3, 7, 9]] + 1e-3
    scene = np.r_[scene[:1], np.full((1, 8), np.nan), scene[1:]]
    model_nan = model.copy()
    model_nan[7] = np.nan
    c = match(scene, model_nan)
    assert isinstance(c, Correspondences)
    np.testing.assert_array_equal(c.scene, [0, 2, 3])     # scene row 1 is NaN
    assert c.model[0] == 3 and c.model[2] == 9 and c.model[1] != 7    # model row 7 is NaN
    d2 = np.sort(np.linalg.norm(np.delete(model, 7, axis=0) - scene[3], axis=1))[:2]
    assert c.ratio[2] == pytest.approx(d2[0] / d2[1])
    assert c.distance[2] == pytest.approx(d2[0])
    assert len(match(scene, model, max_ratio=1e-6)) == 0
    assert len(match(scene, model, max_distance=0.01)) == 3
    assert len(match(np.full((2, 8), np.nan), model)) == 0


def test_match_bad_input():
    with pytest.raises(InputError, match="model_desc"):
        match(np.zeros((3, 352)), np.zeros((3, 33)))
    with pytest.raises(InputError, match="scene_desc"):
        match(np.zeros(352), np.zeros((3, 352)))


def _fpfh(pts, nrm, radius):
    import open3d as o3d
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.normals = o3d.utility.Vector3dVector(nrm)
    f = o3d.pipelines.registration.compute_fpfh_feature(pcd, o3d.geometry.KDTreeSearchParamRadius(radius))
    return np.asarray(f.data).T.copy()


@pytest.mark.parametrize("part, voxel, n_samples", [
    ("faceplate", 0.0015, 15000),
    *[pytest.param(p, 0.001, 20000, marks=pytest.mark.slow)
      for p in ("motor_cap_1", "motor_frame", "motor_cap_2", "faceplate")],
])
def test_shot_matches_better_than_fpfh(part, voxel, n_samples):
    """A paper part and its noisy (0.3 mm), moved copy, at the paper's support radius.

    SHOT's nearest neighbours are right (within R/4 of the true keypoint) far more often
    than Open3D FPFH's at the same radius. Measured on a 1 mm grid (SHOT / FPFH):
    motor_cap_1 0.23 / 0.07, motor_frame 0.31 / 0.16, motor_cap_2 0.30 / 0.14,
    faceplate 0.27 / 0.03; faceplate on a 1.5 mm grid 0.18 / 0.05. (FPFH at this radius takes
    5-20 s per part, hence the slow mark on the 1 mm cases.)
    """
    from taskpose.parts import part_mesh

    mesh = part_mesh(part)
    pts, _ = trimesh.sample.sample_surface(mesh, n_samples, seed=6)
    radius = default_support_radius(mesh.vertices)
    rng = np.random.default_rng(7)
    T = phi([0.01, -0.02, 0.3, 0.5, -0.9, 2.0])
    moved = (pts + rng.normal(0, 0.0003, pts.shape)) @ T[:3, :3].T + T[:3, 3]
    rates = {}
    mp, sp = voxel_downsample(pts, voxel), voxel_downsample(moved, voxel)
    mn, sn = estimate_normals(mp, outward=True), estimate_normals(sp, outward=True)
    kv = keypoint_voxel_for(mp, 600)
    mk, sk = uniform_keypoints(mp, kv), uniform_keypoints(sp, kv)
    descs = {"shot": (shot(sp, sn, sk, radius), shot(mp, mn, mk, radius)),
             "fpfh": (_fpfh(sp, sn, radius)[sk], _fpfh(mp, mn, radius)[mk])}
    for name, (ds, dm) in descs.items():
        c = match(ds, dm)
        back = (sp[sk][c.scene] - T[:3, 3]) @ T[:3, :3]
        rates[name] = float(np.mean(np.linalg.norm(back - mp[mk][c.model], axis=1) < radius / 4))
    print(part, rates)
    assert rates["shot"] > 1.5 * rates["fpfh"]
    assert rates["shot"] > 0.15


# ---------------------------------------------------------------- pipeline

def test_default_support_radius_of_a_rotated_box():
    box = trimesh.creation.box((0.06, 0.04, 0.02))
    box.apply_transform(phi([0.1, 0, 0, 0.3, 0.6, -0.2]))
    want = 0.125 * np.sqrt(0.06 ** 2 + 0.04 ** 2 + 0.02 ** 2)
    assert default_support_radius(box.vertices) == pytest.approx(want, rel=1e-6)


def test_keypoint_voxel_for_hits_the_count():
    rng = np.random.default_rng(8)
    pts = rng.uniform(0, 0.1, (20000, 3))
    kv = keypoint_voxel_for(pts, 1500)
    assert 1300 <= len(uniform_keypoints(pts, kv)) <= 1500


def test_describe_cloud_and_roundtrip(tmp_path):
    from taskpose.features import save_features

    mesh = trimesh.creation.icosphere(4, radius=0.03)
    pts, faces = trimesh.sample.sample_surface(mesh, 8000, seed=9)
    rng = np.random.default_rng(9)
    cloud = PointCloud(pts, None, rng.integers(0, 255, (8000, 3)).astype(np.uint8), "model")
    f = describe_cloud(cloud, 0.002, 0.01, n_keypoints=300)
    assert f.descriptors.shape == (len(f), 352) and np.isfinite(f.descriptors).all()
    assert 200 <= len(f) <= 300 and f.lrf.shape == (len(f), 3, 3)
    assert ((f.normals * f.keypoints).sum(axis=1) > 0).all()          # outward on a sphere
    scene = describe_cloud(PointCloud(pts + [0, 0, 0.5], None, None, "sensor"), 0.002, 0.01,
                           keypoint_voxel=f.keypoint_voxel)
    assert ((scene.normals * scene.keypoints).sum(axis=1) < 0).all()  # towards the sensor at 0
    fc = describe_cloud(cloud, 0.002, 0.01, keypoint_voxel=f.keypoint_voxel, color=True)
    assert fc.descriptors.shape[1] == 1344
    save_features(tmp_path / "f.npz", f)
    g = load_features(tmp_path / "f.npz")
    np.testing.assert_array_equal(g.descriptors, f.descriptors)
    assert g.keypoint_voxel == f.keypoint_voxel and g.radius == f.radius
    with pytest.raises(InputError, match="color"):
        describe_cloud(PointCloud(pts, None, None, "model"), 0.002, 0.01, color=True)
    with pytest.raises(InputError, match="radius"):
        describe_cloud(cloud, 0.002, 0.0)


def test_describe_cloud_uses_given_normals_and_fills_the_missing():
    mesh = trimesh.creation.icosphere(4, radius=0.03)
    pts, faces = trimesh.sample.sample_surface(mesh, 6000, seed=10)
    given = mesh.face_normals[faces].copy()
    given[:50] = np.nan
    f = describe_cloud(PointCloud(pts, given, None, "model"), 0.0015, 0.01, n_keypoints=200)
    assert np.isfinite(f.normals).all()
    # Outward everywhere: the given normals are, and the filled ones follow the model rule.
    assert ((f.normals * f.keypoints).sum(axis=1) > 0.9 * np.linalg.norm(f.keypoints, axis=1)).all()
