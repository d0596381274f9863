"""The authors' released layout: a tiny folder written here, read through load_dataset."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from taskpose.dataset import load_dataset
from taskpose.dataset.authors import AuthorsDataset, fit_intrinsics
from taskpose.dataset.camera import D415_848x480, depth_to_points
from taskpose.dataset.pcd import read_pcd, write_pcd
from taskpose.dataset.render import Renderer, SceneObject, scaled_camera
from taskpose.dataset.scenes import look_at
from taskpose.errors import InputError
from taskpose.parts import part_color, part_mesh

FIXTURE = Path(__file__).parent / "fixtures" / "authors_tiny"
CAM = scaled_camera(D415_848x480(), 0.125)  # 106 x 60


def write_authors_layout(root: Path, folder="Motor-Cap-1", part="motor_cap_1", n_images=2, organized=True,
                         n_samples=120, camera=CAM, rng=0):
    """Render a part on a table into the authors' layout; returns the GT poses and intrinsics."""
    rng = np.random.default_rng(rng)
    import trimesh

    obj = root / folder
    mesh = part_mesh(part)
    table = trimesh.creation.box((1.0, 1.0, 0.02))
    table.apply_translation((0, 0, -0.01 - 0.03))
    poses = []
    for i in range(n_images):
        T_wm = np.eye(4)
        T_ws = look_at([0.1 * (i + 1), -0.2, 0.45], [0, 0, 0], roll=0.1 * i)
        r = Renderer([SceneObject(table, np.eye(4), np.array([150, 150, 150], np.uint8)),
                      SceneObject(mesh, T_wm, part_color(part), 1)])
        out = r.render(camera, T_ws, rng=rng)
        depth_mm = np.round(out.depth * 1e3).astype(np.uint16)
        (obj / "scenes" / "color").mkdir(parents=True, exist_ok=True)
        (obj / "scenes" / "depth").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(obj / "scenes" / "color" / f"{i:04d}_color.jpg"), out.rgb[:, :, ::-1])
        cv2.imwrite(str(obj / "scenes" / "depth" / f"{i:04d}_depth.png"), depth_mm)
        z = depth_mm.astype(np.float64) * 1e-3
        v, u = np.mgrid[0:camera.height, 0:camera.width]
        pts = np.stack([(u - camera.K[0, 2]) * z / camera.K[0, 0], (v - camera.K[1, 2]) * z / camera.K[1, 1], z], -1)
        pts[z == 0] = np.nan
        pts = pts.reshape(-1, 3)
        cols = out.rgb.reshape(-1, 3)
        if organized:
            write_pcd(obj / "scenes" / "pcd" / f"{i:04d}_cloud.pcd", pts, cols, camera.width, camera.height)
        else:
            ok = np.isfinite(pts).all(1)
            write_pcd(obj / "scenes" / "pcd" / f"{i:04d}_cloud.pcd", pts[ok], cols[ok])
        T_sm = np.linalg.inv(T_ws) @ T_wm
        (obj / "gt").mkdir(parents=True, exist_ok=True)
        np.savetxt(obj / "gt" / f"{i:04d}_gt_full.txt", T_sm)
        poses.append(T_sm)
    model_pts = mesh.sample(500, seed=1) if "seed" in mesh.sample.__code__.co_varnames else mesh.sample(500)
    write_pcd(obj / "model" / "model.pcd", model_pts, np.tile(part_color(part), (len(model_pts), 1)), binary=False)
    from taskpose.success.synthetic import sample_synthetic

    s = sample_synthetic(part_task(part), n_samples, rng=1)
    (obj / "sigmas").mkdir(parents=True, exist_ok=True)
    np.savetxt(obj / "sigmas" / "training_samples.txt", np.column_stack([s.theta, s.y]), fmt="%.6g")
    return poses


def part_task(part):
    from taskpose.tasks import builtin_task_names, load_task

    return next(load_task(n) for n in builtin_task_names() if load_task(n).part == part)


@pytest.fixture(scope="module")
def authors(tmp_path_factory):
    root = tmp_path_factory.mktemp("authors")
    poses = write_authors_layout(root)
    write_authors_layout(root, folder="faceplate", part="faceplate", n_images=1, organized=False)
    return root, poses


def test_loads_with_the_bop_interface(authors):
    root, poses = authors
    ds = load_dataset(root)
    assert isinstance(ds, AuthorsDataset)
    assert ds.obj_ids == [1, 4]  # folder names matched to the parts' BOP ids
    assert [(t.scene_id, t.im_id, t.obj_id, t.task) for t in ds.targets()] == \
        [(1, 0, 1, "task1"), (1, 1, 1, "task1"), (4, 0, 4, "task4")]
    assert all(t.setting is None for t in ds.targets())
    for i, T in enumerate(poses):
        g, = ds.gt(1, i)
        assert g.obj_id == 1
        np.testing.assert_allclose(g.T_sensor_model, T, atol=1e-6)
        np.testing.assert_allclose(ds.T_sensor_grasp(1, i), T, atol=1e-6)  # built-in grasp = model frame
    assert set(ds.tasks()) == {"task1", "task4"}


def test_intrinsics_and_depth_unit_are_fitted_to_the_organised_cloud(authors):
    root, _ = authors
    ds = load_dataset(root)
    cam = ds.camera(1, 0)
    np.testing.assert_allclose(cam.K, CAM.K, atol=1e-3)
    assert cam.depth_scale == pytest.approx(1.0, rel=1e-4)
    assert "fitted" in ds.camera_source(1)
    # The depth in metres agrees with the released cloud.
    depth = ds.depth(1, 0)
    pcd = read_pcd(root / "Motor-Cap-1" / "scenes" / "pcd" / "0000_cloud.pcd")
    z = pcd.points[:, 2].reshape(depth.shape)
    ok = np.isfinite(z)
    np.testing.assert_allclose(depth[ok], z[ok], atol=1e-6)
    # Without an organised cloud a D415 of the image's size is assumed.
    assert "assumed" in ds.camera_source(4)
    assert ds.camera(4, 0).hfov_deg == pytest.approx(65.0)


def test_scene_and_model_clouds(authors):
    root, poses = authors
    ds = load_dataset(root)
    cloud = ds.scene_cloud(1, 0)
    assert cloud.colors is not None and np.isfinite(cloud.points).all()
    assert len(cloud) == (ds.depth(1, 0) > 0).sum()
    model = ds.model_cloud(1)
    assert len(model) == 500 and model.frame == "model"
    np.testing.assert_array_equal(model.colors[0], part_color("motor_cap_1"))
    assert ds.model_mesh(1) is None
    assert ds.model_info(1)["diameter"] == pytest.approx(np.linalg.norm([0.11, 0.08, 0.034]), rel=0.1)
    # From the depth and the fitted intrinsics, with a mask: the same points as the cloud.
    mask = ds.depth(1, 0) > 0
    c2 = ds.scene_cloud(1, 0, mask=mask)
    np.testing.assert_allclose(np.sort(c2.points[:, 2]), np.sort(cloud.points[:, 2]), atol=1e-6)


def test_task_model_is_fitted_to_the_released_samples(authors, tmp_path):
    root, _ = authors
    ds = load_dataset(root)
    theta, y = ds.training_samples(1)
    assert theta.shape == (120, 6) and set(np.unique(y)) <= {0, 1}
    path = ds.task_model("task1")
    assert path.is_file()
    from taskpose.success import SuccessModel

    assert SuccessModel.load(path).theta_.shape == (120, 6)
    with pytest.raises(InputError, match="unknown task"):
        ds.task_model("task2")


def test_settings_file(authors, tmp_path):
    import shutil

    root, _ = authors
    copy = tmp_path / "a"
    shutil.copytree(root, copy)
    (copy / "Motor-Cap-1" / "settings.txt").write_text("0000 single\n0001 occ\n")
    assert [t.setting for t in load_dataset(copy).targets()][:2] == ["single", "occ"]
    (copy / "Motor-Cap-1" / "settings.txt").write_text("0000 cluttered\n")
    with pytest.raises(InputError, match=r"settings\.txt: row 1"):
        load_dataset(copy)


def test_bad_ground_truth_files(authors, tmp_path):
    import shutil

    root, _ = authors
    copy = tmp_path / "a"
    shutil.copytree(root, copy)
    gt = copy / "Motor-Cap-1" / "gt" / "0001_gt_full.txt"
    gt.write_text("1 0 0 0\n0 1 0 0\n0 0 1 0.4\n")
    with pytest.raises(InputError, match=r"0001_gt_full\.txt: expected 16 numbers"):
        load_dataset(copy).gt(1, 1)
    gt.write_text("1 0 0 0\n0 1 0 0\n0 0 1 400\n0 0 0 1\n")
    with pytest.raises(InputError, match=r"0001_gt_full\.txt: translation .*millimetres"):
        load_dataset(copy).gt(1, 1)


def test_fit_intrinsics_recovers_a_known_camera():
    cam = D415_848x480()
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 1.0, (cam.height, cam.width))
    pts, _ = depth_to_points(depth, cam.K)
    np.testing.assert_allclose(fit_intrinsics(pts, cam.width, cam.height), cam.K, atol=1e-6)


def test_pcd_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    p = rng.normal(size=(20, 3)).astype(np.float32)
    c = rng.integers(0, 255, (20, 3)).astype(np.uint8)
    for binary in (True, False):
        write_pcd(tmp_path / "a.pcd", p, c, binary=binary)
        d = read_pcd(tmp_path / "a.pcd")
        np.testing.assert_allclose(d.points, p, rtol=1e-6)
        np.testing.assert_array_equal(d.colors, c)
        assert (d.width, d.height) == (20, 1) and not d.organized


def test_committed_fixture_loads():
    ds = load_dataset(FIXTURE)
    assert ds.obj_ids == [1]
    t, = ds.targets()
    assert (t.task, t.setting) == ("task1", "occ")
    assert ds.depth(1, 0).max() > 0.3
    assert len(ds.model_cloud(1)) > 10


def test_pcd_binary_compressed_through_open3d(tmp_path):
    import open3d as o3d

    rng = np.random.default_rng(0)
    p = rng.normal(size=(50, 3))
    c = rng.random((50, 3))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pc.colors = o3d.utility.Vector3dVector(c)
    o3d.io.write_point_cloud(str(tmp_path / "c.pcd"), pc, compressed=True)
    assert b"binary_compressed" in (tmp_path / "c.pcd").read_bytes()[:300]
    d = read_pcd(tmp_path / "c.pcd")
    np.testing.assert_allclose(d.points, p, atol=1e-6)  # float32 in the file, order kept
    np.testing.assert_allclose(d.colors / 255.0, c, atol=1 / 255)
