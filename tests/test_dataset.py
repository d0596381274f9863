"""BOP reading and writing: a hand-written tiny dataset, a round trip, and bad input."""
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from taskpose.cloud import PointCloud
from taskpose.dataset import Camera, GtInstance, Target, load_dataset
from taskpose.dataset.bop import models_info_entry, pose_from_bop, pose_to_bop, write_json, write_models
from taskpose.dataset.camera import D415_848x480, depth_to_points, project
from taskpose.dataset.images import write_depth_png
from taskpose.dataset.ply import read_ply, write_ply
from taskpose.errors import InputError

TINY = Path(__file__).parent / "fixtures" / "bop_tiny"


@pytest.fixture
def tiny(tmp_path):
    dst = tmp_path / "bop_tiny"
    shutil.copytree(TINY, dst)
    return dst


# --- the hand-written dataset -----------------------------------------------------------------

def test_tiny_bop_loads_in_metres():
    ds = load_dataset(TINY)
    assert ds.obj_ids == [1, 2]
    assert ds.scene_ids == [1]
    assert ds.targets() == [Target(1, 0, 1, 1, None, None), Target(1, 1, 1, 1, "task1", "multi")]
    cam = ds.camera(1, 0)
    assert isinstance(cam, Camera)
    np.testing.assert_allclose(cam.K, [[500, 0, 19.5], [0, 500, 14.5], [0, 0, 1]])
    assert (cam.width, cam.height, cam.depth_scale) == (40, 30, 0.1)
    depth = ds.depth(1, 0)
    assert depth.shape == (30, 40) and depth.dtype == np.float64
    assert depth[0, 0] == 0.0  # the missing pixel
    assert depth[1, 1] == pytest.approx(0.500) and depth[10, 15] == pytest.approx(0.480)
    rgb = ds.rgb(1, 0)
    assert rgb.shape == (30, 40, 3) and tuple(rgb[10, 15]) == (200, 30, 30)  # RGB order, not BGR


def test_tiny_bop_ground_truth_and_models():
    ds = load_dataset(TINY)
    gts = ds.gt(1, 1)
    assert [g.obj_id for g in gts] == [1, 2]
    assert isinstance(gts[0], GtInstance)
    np.testing.assert_allclose(gts[0].T_sensor_model[:3, 3], [0, 0, 0.49])
    np.testing.assert_allclose(gts[1].T_sensor_model[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert gts[0].visib_fract == 1.0
    info = ds.model_info(1)
    assert info["diameter"] == pytest.approx(0.034641)
    np.testing.assert_allclose(info["size"], [0.02] * 3)
    assert info["symmetries_discrete"].shape == (1, 4, 4)
    mesh = ds.model_mesh(1)
    assert mesh is not None and len(mesh.faces) == 12
    np.testing.assert_allclose(mesh.bounds, [[-0.01] * 3, [0.01] * 3])
    # A model with faces is sampled on its surface; one without is its own cloud.
    cloud = ds.model_cloud(1)
    assert cloud.frame == "model" and len(cloud) >= 1000
    assert np.abs(cloud.points).max() <= 0.01 + 1e-9
    assert np.isclose(np.abs(cloud.points).max(axis=1), 0.01).all()  # every sample on a face
    assert tuple(cloud.colors[0]) == (200, 30, 30)
    assert ds.model_mesh(2) is None
    c2 = ds.model_cloud(2)
    assert len(c2) == 4 and c2.normals is not None
    np.testing.assert_allclose(c2.points[1], [0.03, 0, 0])
    assert ds.tasks() == {}


def test_tiny_bop_scene_cloud_and_mask_agree_with_the_cube():
    ds = load_dataset(TINY)
    mask = ds.mask_visib(1, 0, 0)
    assert mask.sum() == 400
    cloud = ds.scene_cloud(1, 0, mask=mask)
    assert len(cloud) == 400 and cloud.colors is not None
    # Points of the masked front face lie on the cube's face z = -10 mm at the GT pose.
    T = ds.gt(1, 0)[0].T_sensor_model
    p_model = (cloud.points - T[:3, 3]) @ T[:3, :3]
    np.testing.assert_allclose(p_model[:, 2], -0.01, atol=1e-6)
    assert np.abs(p_model[:, :2]).max() <= 0.0101
    full = ds.scene_cloud(1, 0)
    assert len(full) == 30 * 40 - 1


# --- round trip ---------------------------------------------------------------------------------

def _write_small_dataset(root: Path, rng):
    mesh = trimesh.creation.box((0.04, 0.03, 0.02))
    mesh.visual.vertex_colors = np.tile([10, 200, 30, 255], (len(mesh.vertices), 1))
    cloud = PointCloud(rng.uniform(-0.02, 0.02, (50, 3)), None, rng.integers(0, 255, (50, 3)), "model")
    cloud = PointCloud(cloud.points, cloud.points / np.linalg.norm(cloud.points, axis=1, keepdims=True),
                       cloud.colors, "model")
    write_models(root, {7: mesh}, {7: cloud})
    cam = D415_848x480(depth_scale=0.1)
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
    T[:3, 3] = [0.01, -0.02, 0.45]
    depth = np.zeros((cam.height, cam.width))
    depth[100:200, 300:400] = rng.uniform(0.3, 0.8, (100, 100))
    sdir = root / "test" / "000003"
    write_depth_png(sdir / "depth" / "000005.png", depth, 0.1)
    cv2.imwrite(str(sdir / "rgb" / "000005.png"), np.zeros((cam.height, cam.width, 3), np.uint8))
    write_json(sdir / "scene_camera.json", {"5": {"cam_K": cam.K.reshape(-1).tolist(), "depth_scale": 0.1}})
    write_json(sdir / "scene_gt.json", {"5": [{**pose_to_bop(T), "obj_id": 7}]})
    write_json(sdir / "scene_gt_info.json", {"5": [{"visib_fract": 0.25}]})
    write_json(root / "test_targets_bop19.json",
               [{"scene_id": 3, "im_id": 5, "obj_id": 7, "inst_count": 1, "task": "taskX", "setting": "occ"}])
    return mesh, cloud, T, depth



def test_models_are_cached_per_dataset_and_freed_with_it():
    import gc
    import weakref

    ds = load_dataset(TINY)
    assert ds.model_cloud(1) is ds.model_cloud(1)  # read once
    assert load_dataset(TINY).model_cloud(1) is not ds.model_cloud(1)  # per dataset, not global
    ref = weakref.ref(ds)
    del ds
    gc.collect()
    assert ref() is None  # no process-wide cache keeps a dataset (and its models) alive

def test_round_trip_write_read(tmp_path):
    rng = np.random.default_rng(3)
    mesh, cloud, T, depth = _write_small_dataset(tmp_path, rng)
    ds = load_dataset(tmp_path)
    assert ds.obj_ids == [7]
    assert ds.targets() == [Target(3, 5, 7, 1, "taskX", "occ")]
    g, = ds.gt(3, 5)
    np.testing.assert_allclose(g.T_sensor_model, T, atol=1e-9)
    assert g.visib_fract == 0.25
    # Depth survives to the depth unit (0.1 mm): half a unit at most.
    assert np.abs(ds.depth(3, 5) - depth).max() <= 0.5e-4 + 1e-12
    m = ds.model_mesh(7)
    np.testing.assert_allclose(m.vertices, mesh.vertices, atol=1e-6)  # float32 mm in the file
    np.testing.assert_array_equal(m.faces, mesh.faces)
    c = ds.model_cloud(7)  # the reconstruction, not mesh samples
    np.testing.assert_allclose(c.points, cloud.points, atol=1e-6)
    np.testing.assert_array_equal(c.colors, cloud.colors)
    np.testing.assert_allclose(c.normals, cloud.normals, atol=1e-6)
    info = ds.model_info(7)
    assert info["diameter"] == pytest.approx(np.linalg.norm([0.04, 0.03, 0.02]), rel=1e-6)


def test_pose_bop_conversion_round_trip():
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.rotation_matrix(0.7, [1, 2, 3])[:3, :3]
    T[:3, 3] = [0.1, -0.2, 0.5]
    doc = pose_to_bop(T)
    assert doc["cam_t_m2c"] == pytest.approx([100.0, -200.0, 500.0])
    np.testing.assert_allclose(pose_from_bop(doc["cam_R_m2c"], doc["cam_t_m2c"], "x", "y"), T)


def test_ply_binary_and_ascii_agree(tmp_path):
    rng = np.random.default_rng(0)
    v = rng.normal(size=(30, 3))
    f = rng.integers(0, 30, (20, 3))
    write_ply(tmp_path / "a.ply", v, v / np.linalg.norm(v, axis=1, keepdims=True), rng.integers(0, 255, (30, 3)), f)
    b = read_ply(tmp_path / "a.ply")
    np.testing.assert_allclose(b.vertices, v, rtol=1e-6)
    np.testing.assert_array_equal(b.faces, f)
    a = read_ply(TINY / "models" / "obj_000001.ply")
    assert a.vertices.shape == (8, 3) and a.faces.shape == (12, 3) and a.normals is None


def test_models_info_entry_diameter_is_the_largest_vertex_distance():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(200, 3)) * 0.05
    d = max(np.linalg.norm(a - b) for a in v for b in v)
    assert models_info_entry(v)["diameter"] == pytest.approx(d * 1e3)


def test_depth_to_points_inverts_projection():
    K = D415_848x480().K
    rng = np.random.default_rng(2)
    depth = rng.uniform(0.3, 0.9, (480, 848))
    pts, idx = depth_to_points(depth, K)
    uv = project(pts, K)
    np.testing.assert_allclose(uv, idx[:, ::-1], atol=1e-9)


def test_d415_intrinsics_have_a_65_degree_field_of_view():
    cam = D415_848x480()
    assert cam.hfov_deg == pytest.approx(65.0, abs=0.5)
    assert (cam.width, cam.height) == (848, 480)


# --- bad input ----------------------------------------------------------------------------------

def test_missing_json_names_the_file(tiny):
    (tiny / "test" / "000001" / "scene_gt.json").unlink()
    with pytest.raises(InputError, match=r"scene_gt\.json.*not found"):
        load_dataset(tiny)


def test_malformed_json_names_the_file(tiny):
    (tiny / "test" / "000001" / "scene_camera.json").write_text('{"0": {"cam_K": [1, 2,')
    with pytest.raises(InputError, match=r"scene_camera\.json: malformed JSON"):
        load_dataset(tiny)
    (tiny / "models" / "models_info.json").write_text("not json")
    with pytest.raises(InputError, match=r"models_info\.json: malformed JSON"):
        load_dataset(tiny)


@pytest.mark.parametrize("image", [np.full((30, 40), 50, np.uint8), np.full((30, 40, 3), 500, np.uint16)])
def test_depth_png_of_the_wrong_type(tiny, image):
    path = tiny / "test" / "000001" / "depth" / "000000.png"
    cv2.imwrite(str(path), image)
    ds = load_dataset(tiny)
    with pytest.raises(InputError, match=r"000000\.png: depth must be a single-channel uint16 PNG"):
        ds.depth(1, 0)


def test_unknown_object_ids(tiny):
    p = tiny / "test" / "000001" / "scene_gt.json"
    doc = json.loads(p.read_text())
    doc["1"][1]["obj_id"] = 9
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"scene_gt\.json: field '1\[1\]\.obj_id': unknown obj_id 9"):
        load_dataset(tiny)


def test_unknown_object_id_in_targets(tiny):
    p = tiny / "test_targets_bop19.json"
    p.write_text(json.dumps([{"im_id": 0, "inst_count": 1, "obj_id": 5, "scene_id": 1}]))
    with pytest.raises(InputError, match=r"test_targets_bop19\.json: row 0: field 'obj_id': unknown obj_id 5"):
        load_dataset(tiny)
    with pytest.raises(InputError, match=r"models_info\.json: unknown obj_id 3"):
        TINY_DS.model_info(3)


TINY_DS = load_dataset(TINY)


def test_model_in_metres_with_info_in_mm(tiny):
    # The PLY was written in metres: its size is a thousand times off the diameter of models_info.json.
    ply = tiny / "models" / "obj_000001.ply"
    text = ply.read_text().replace("-10 ", "-0.01 ").replace("10 ", "0.01 ")
    ply.write_text(text)
    ds = load_dataset(tiny)
    with pytest.raises(InputError, match=r"obj_000001\.ply: model extent .* mm/m mix-up"):
        ds.model_mesh(1)


def test_models_info_in_metres(tiny):
    p = tiny / "models" / "models_info.json"
    doc = json.loads(p.read_text())
    doc["1"]["diameter"] = 0.034641
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"models_info\.json: field '1\.diameter'.*were metres written"):
        load_dataset(tiny)


def test_translations_in_metres(tiny):
    p = tiny / "test" / "000001" / "scene_gt.json"
    p.write_text(p.read_text().replace("490.0", "0.49").replace("600.0", "0.6").replace("100.0", "0.1"))
    with pytest.raises(InputError, match=r"scene_gt\.json: field 'cam_t_m2c'.*millimetres"):
        load_dataset(tiny)


def test_not_a_dataset(tmp_path):
    with pytest.raises(InputError, match="neither a BOP dataset"):
        load_dataset(tmp_path)
    with pytest.raises(InputError, match="not found"):
        load_dataset(tmp_path / "nope")


def test_ply_with_texture_lists_on_faces(tmp_path):
    """YCB-V style: binary faces carrying a ``texcoord`` list besides the vertex indices."""
    v = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], np.float32)
    faces = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], np.int32)
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
              "property float z\nproperty float texture_u\nproperty float texture_v\nelement face 4\n"
              "property list uchar int vertex_indices\nproperty list uchar float texcoord\nend_header\n")
    body = b""
    for p in v:
        body += np.r_[p, 0.5, 0.5].astype("<f4").tobytes()
    for f in faces:
        body += np.uint8(3).tobytes() + f.astype("<i4").tobytes() + np.uint8(6).tobytes() + \
            np.zeros(6, "<f4").tobytes()
    (tmp_path / "m.ply").write_bytes(header.encode() + body)
    ply = read_ply(tmp_path / "m.ply")
    np.testing.assert_array_equal(ply.vertices, v)
    np.testing.assert_array_equal(ply.faces, faces)
    assert ply.colors is None and ply.normals is None


def test_ply_polygons_are_fanned_into_triangles(tmp_path):
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
              "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n")
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1]], "<f4")
    body = v.tobytes() + np.uint8(4).tobytes() + np.array([0, 1, 2, 3], "<i4").tobytes() + \
        np.uint8(3).tobytes() + np.array([0, 1, 4], "<i4").tobytes()
    (tmp_path / "q.ply").write_bytes(header.encode() + body)
    np.testing.assert_array_equal(read_ply(tmp_path / "q.ply").faces, [[0, 1, 2], [0, 2, 3], [0, 1, 4]])
