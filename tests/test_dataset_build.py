"""The generator end to end on a tiny build: GT against the rendered depth, files, resume, CLI."""
import json
import shutil

import numpy as np
import pytest
import trimesh

from taskpose.cli import main
from taskpose.dataset import load_dataset
from taskpose.dataset.build import build_dataset, render_image
from taskpose.dataset.noise import StereoNoise
from taskpose.parts import DEFAULT_PART_VERSION, part_mesh
from taskpose.tasks import load_task

NOISELESS = StereoNoise(subpixel=0.0, dropout=0.0, edge_width_px=0, shadow=False, grazing_start_deg=89.0,
                        grazing_end_deg=89.9)
PART = "faceplate"  # obj 4, task 4: the cheapest part to render


@pytest.fixture(scope="module")
def task_models(tmp_path_factory):
    """Quick stand-ins for fitted task models (fixed bandwidth, few samples), marked provisional."""
    from taskpose.success import SuccessModel
    from taskpose.success.synthetic import sample_synthetic

    folder = tmp_path_factory.mktemp("task_models")
    for name in ("task1", "task4"):
        task = load_task(name)
        s = sample_synthetic(task, 300, rng=0)
        width = task.limits[:, 1] - task.limits[:, 0]
        SuccessModel(bandwidth=0.1 * width, limits=task.limits).fit(
            s.theta, s.y, provenance={"provisional": True, "task": name}).save(folder / f"{name}.npz")
        (folder / f"{name}_samples.csv").write_text("tx,ty,tz,rx,ry,rz,y\n0,0,0,0,0,0,1\n")
    return folder


@pytest.fixture(scope="module")
def clean(tmp_path_factory, task_models):
    out = tmp_path_factory.mktemp("clean")
    build_dataset(out, images_per_setting=1, seed=5, workers=1, parts=[PART, "motor_cap_1"], model_views=6,
                  noise=NOISELESS, task_models=task_models, progress=False, log=lambda *a: None)
    return out


@pytest.fixture(scope="module")
def noisy(tmp_path_factory, task_models):
    out = tmp_path_factory.mktemp("noisy")
    build_dataset(out, images_per_setting=1, seed=5, workers=1, parts=[PART], model_views=6,
                  task_models=task_models, progress=False, log=lambda *a: None)
    return out


def _mesh_distance(mesh, points):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy()


def _median_distance_to_model(ds, target):
    """Median distance (m) of the observed points of the target's visible mask to its GT-placed mesh."""
    gts = ds.gt(target.scene_id, target.im_id)
    k = [g.obj_id for g in gts].index(target.obj_id)
    mask = ds.mask_visib(target.scene_id, target.im_id, k)
    cloud = ds.scene_cloud(target.scene_id, target.im_id, mask=mask)
    T = gts[k].T_sensor_model
    p_model = (cloud.points - T[:3, 3]) @ T[:3, :3]
    dist = _mesh_distance(ds.model_mesh(target.obj_id), p_model)
    return float(np.median(dist)), len(p_model)


def test_ground_truth_lands_on_the_rendered_depth_without_noise(clean):
    ds = load_dataset(clean)
    assert len(ds.targets()) == 6
    for t in ds.targets():
        med, n = _median_distance_to_model(ds, t)
        assert n > 200
        assert med < 2e-3  # the bound; in fact the depth unit's rounding
        assert med < 1e-4


def test_ground_truth_lands_on_the_noisy_depth(noisy):
    ds = load_dataset(noisy)
    for t in ds.targets():
        med, n = _median_distance_to_model(ds, t)
        assert med < 2e-3


def test_layout_annotations_and_tasks(clean):
    ds = load_dataset(clean)
    assert ds.obj_ids == [1, 4]
    settings = {(t.obj_id, t.setting) for t in ds.targets()}
    assert settings == {(o, s) for o in (1, 4) for s in ("single", "multi", "occ")}
    for t in ds.targets():
        assert t.task == {1: "task1", 4: "task4"}[t.obj_id] and t.inst_count == 1
        gts = ds.gt(t.scene_id, t.im_id)
        assert gts[0].obj_id == t.obj_id  # the target first, once
        assert [g.obj_id for g in gts].count(t.obj_id) == 1
        cam = ds.camera(t.scene_id, t.im_id)
        assert (cam.width, cam.height) == (848, 480) and 64 < cam.hfov_deg < 66
        assert ds.rgb(t.scene_id, t.im_id).shape == (480, 848, 3)
        # The canonical grasp in the sensor frame is the GT pose composed with the task's grasp.
        task = ds.tasks()[t.task]
        np.testing.assert_allclose(ds.T_sensor_grasp(t.scene_id, t.im_id),
                                   gts[0].T_sensor_model @ task.T_model_grasp, atol=1e-9)
        vf = gts[0].visib_fract
        if t.setting == "occ":
            assert 0.25 <= vf <= 0.85
        elif t.setting == "single":
            assert vf == pytest.approx(1.0)
        # Every annotated part rests on the table: its lowest point at world z = 0 (scene_camera's w2c).
        cam_doc = json.loads((clean / "test" / f"{t.scene_id:06d}" / "scene_camera.json").read_text())[str(t.im_id)]
        T_cw = np.eye(4)
        T_cw[:3, :3] = np.reshape(cam_doc["cam_R_w2c"], (3, 3))
        T_cw[:3, 3] = np.asarray(cam_doc["cam_t_w2c"]) * 1e-3
        for g in gts:
            T_wm = np.linalg.inv(T_cw) @ g.T_sensor_model
            z = trimesh.transform_points(ds.model_mesh(g.obj_id).vertices, T_wm)[:, 2]
            assert z.min() == pytest.approx(0.0, abs=1e-6)
        # scene_gt_info agrees with the mask file.
        info = ds.gt_info(t.scene_id, t.im_id)[0]
        assert ds.mask_visib(t.scene_id, t.im_id, 0).sum() == info["px_count_visib"]
    # Models: the exact mesh in mm and the fused cloud, both in the model frame.
    mesh = ds.model_mesh(4)
    np.testing.assert_allclose(mesh.bounds, part_mesh(PART).bounds, atol=1e-6)
    cloud = ds.model_cloud(4)
    dist = _mesh_distance(mesh, cloud.points)
    assert np.median(dist) < 1e-3 and cloud.colors is not None and cloud.normals is not None
    from scipy.spatial.distance import pdist

    assert ds.model_info(4)["diameter"] == pytest.approx(pdist(mesh.vertices).max(), rel=1e-5)
    # The faceplate turned over about its y axis is itself (through holes); motor cap 1 has no symmetry.
    sym = ds.model_info(4)["symmetries_discrete"]
    assert len(sym) == 1
    np.testing.assert_allclose(sym[0][:3, :3], np.diag([-1.0, 1.0, -1.0]), atol=1e-9)
    assert len(ds.model_info(1)["symmetries_discrete"]) == 0
    # Task files copy the built-in ones and point at the copied (here provisional) model.
    tasks = ds.tasks()
    assert set(tasks) == {"task1", "task4"}
    for name, task in tasks.items():
        builtin = load_task(name)
        np.testing.assert_array_equal(task.limits, builtin.limits)
        assert ds.task_model(name).is_file()
        assert (clean / "tasks" / f"{name}_samples.csv").is_file()  # copied with the model
        prov = json.loads((clean / "tasks" / f"{name}_provenance.json").read_text())
        assert prov["provisional"] is True
        assert "PROVISIONAL" in task.notes


def test_provisional_model_from_the_synthetic_success_function(tmp_path):
    from taskpose.dataset.build import fit_provisional_model
    from taskpose.success import SuccessModel

    task = load_task("task4")
    assert fit_provisional_model(task, tmp_path / "task4.npz", seed=1, n_samples=400)
    model = SuccessModel.load(tmp_path / "task4.npz")
    assert model.metadata_["provisional"] is True
    assert model.theta_.shape == (400, 6)
    assert model.predict_proba(np.zeros((1, 6)))[0] > 0.5  # the canonical grasp succeeds
    assert (tmp_path / "task4_samples.csv").is_file() and (tmp_path / "task4_validation.png").is_file()


def test_same_seed_same_images_and_resume(clean, task_models, tmp_path):
    """Rebuilding one image from its job reproduces it; a build with records missing resumes them."""
    out = tmp_path / "copy"
    shutil.copytree(clean, out)
    (out / "dataset_info.json").unlink()
    log = out / ".build" / "records.jsonl"
    lines = log.read_text().splitlines()
    dropped = json.loads(lines[-1])
    log.write_text("\n".join(lines[:-1]) + "\n")
    depth_file = out / "test" / f"{dropped['scene_id']:06d}" / "depth" / f"{dropped['im_id']:06d}.png"
    before = depth_file.read_bytes()
    depth_file.unlink()
    build_dataset(out, images_per_setting=1, seed=5, workers=1, parts=[PART, "motor_cap_1"], model_views=6,
                  noise=NOISELESS, task_models=task_models, progress=False, log=lambda *a: None)
    assert depth_file.read_bytes() == before
    assert json.loads(log.read_text().splitlines()[-1])["gt"] == dropped["gt"]
    # A finished build is reused as it is; another seed in the same folder is refused.
    messages = []
    build_dataset(out, images_per_setting=1, seed=5, parts=[PART, "motor_cap_1"], model_views=6, noise=NOISELESS,
                  task_models=task_models, log=messages.append)
    assert "reusing" in messages[0]
    from taskpose.errors import InputError

    with pytest.raises(InputError, match="another configuration"):
        build_dataset(out, images_per_setting=2, seed=6, parts=[PART, "motor_cap_1"], model_views=6,
                      noise=NOISELESS, log=lambda *a: None)


def test_image_seeds_do_not_depend_on_the_build_size(clean, tmp_path):
    """Image j of (part, setting) is the same in a small and a large build (its seed index is fixed)."""
    rec = json.loads((clean / ".build" / "records.jsonl").read_text().splitlines()[0])
    cfg = json.loads((clean / ".build" / "config.json").read_text())
    job = {"kind": "image", "root": str(tmp_path), "part_index": [PART, "motor_cap_1"].index(
        {4: PART, 1: "motor_cap_1"}[rec["target"]["obj_id"]]), "setting": rec["target"]["setting"],
        "scene_id": rec["scene_id"], "im_id": rec["im_id"], "config": {**cfg, "images_per_setting": 50}}
    s = ("single", "multi", "occ").index(rec["target"]["setting"])
    job["seed_index"] = (job["part_index"] * 3 + s) * 100_000 + rec["im_id"]
    again = render_image(job)
    assert again["gt"] == rec["gt"]


def test_cli_info_and_show(clean, tmp_path, capsys):
    assert main(["dataset", "info", str(clean)]) == 0
    text = capsys.readouterr().out
    assert "6 targets" in text and "PROVISIONAL" in text and "occ" in text
    out = tmp_path / "view.png"
    assert main(["dataset", "show", str(clean), "--scene", "1", "--image", "0", "-o", str(out)]) == 0
    import cv2

    img = cv2.imread(str(out))
    assert img.shape == (480, 848, 3)
    raw = load_dataset(clean).rgb(1, 0)
    assert np.abs(img[:, :, ::-1].astype(int) - raw).max() > 50  # the overlay changed the image
    assert main(["dataset", "info", str(tmp_path / "missing")]) == 2


def test_cli_build(tmp_path, task_models, capsys):
    out = tmp_path / "ds"
    args = ["dataset", "build", "-o", str(out), "--images-per-setting", "1", "--parts", "faceplate",
            "--model-views", "4", "--workers", "1", "--task-models", str(task_models), "--seed", "3"]
    assert main(args) == 0
    assert "3 images, 3 targets" in capsys.readouterr().out
    assert (out / "dataset_info.json").is_file()
    assert main(args) == 0  # complete: reused
    assert main(["dataset", "build", "-o", str(tmp_path / "x"), "--parts", "gearbox"]) == 2
    assert "unknown parts" in capsys.readouterr().err


@pytest.mark.slow
def test_two_workers_build_the_same_dataset(clean, task_models, tmp_path):
    out = tmp_path / "par"
    build_dataset(out, images_per_setting=1, seed=5, workers=2, parts=[PART, "motor_cap_1"], model_views=6,
                  noise=NOISELESS, task_models=task_models, progress=False, log=lambda *a: None)
    for f in sorted((clean / "test").rglob("*.png")) + sorted((clean / "test").rglob("*.json")):
        assert (out / f.relative_to(clean)).read_bytes() == f.read_bytes(), f.name
    for f in sorted((clean / "models_reconstructed").glob("*.ply")):
        assert (out / f.relative_to(clean)).read_bytes() == f.read_bytes()


# --- parts version ----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def v2(tmp_path_factory, task_models):
    """Motor cap 1 and the faceplate in version 2 (issue 16's one-sided features), noiseless."""
    out = tmp_path_factory.mktemp("v2")
    build_dataset(out, images_per_setting=1, seed=5, workers=1, parts=["motor_cap_1", PART], model_views=6,
                  settings=("single", "multi"), noise=NOISELESS, task_models=task_models, progress=False,
                  log=lambda *a: None, parts_version=2)
    return out


def _is_symmetry(mesh, S, tol=2e-4):
    """Whether S maps the mesh's surface onto itself (its sampled points stay within ``tol`` of it)."""
    from taskpose.dataset.surface import sample_mesh_cloud

    pts = sample_mesh_cloud(mesh.vertices, mesh.faces, spacing=2e-3, seed=1).points
    return float(_mesh_distance(mesh, pts @ S[:3, :3].T + S[:3, 3]).max()) < tol


def test_parts_version_2_is_recorded_and_used_for_models_scenes_and_symmetries(v2, clean):
    from taskpose.dataset.build import dataset_parts_version
    from taskpose.parts import feature_mesh

    info = json.loads((v2 / "dataset_info.json").read_text())
    assert info["parts_version"] == 2 and info["config"]["parts_version"] == 2
    assert dataset_parts_version(v2) == 2 and dataset_parts_version(clean) == DEFAULT_PART_VERSION == 2
    ds = load_dataset(v2)
    # the models are version 2's meshes (the features add volume; the faceplate is unchanged)
    for obj_id, name in ((1, "motor_cap_1"), (4, PART)):
        m = ds.model_mesh(obj_id)
        assert m.volume == pytest.approx(part_mesh(name, 2).volume, rel=1e-6)
    assert ds.model_mesh(1).volume > part_mesh("motor_cap_1", 1).volume * 1.05
    assert np.median(_mesh_distance(ds.model_mesh(1), ds.model_cloud(1).points)) < 1e-3  # the fused cloud too
    # the rendered scenes show version 2: the GT-placed v2 mesh explains the depth, and some of the
    # observed points lie on the features, where version 1 has nothing
    features = feature_mesh("motor_cap_1")
    for t in ds.targets():
        med, n = _median_distance_to_model(ds, t)
        assert med < 1e-4
        if t.obj_id == 1 and t.setting == "single":
            gts = ds.gt(t.scene_id, t.im_id)
            cloud = ds.scene_cloud(t.scene_id, t.im_id, mask=ds.mask_visib(t.scene_id, t.im_id, 0))
            T = gts[0].T_sensor_model
            p_model = (cloud.points - T[:3, 3]) @ T[:3, :3]
            # points on the features that version 1's surface is more than 2 mm from
            on_features = int(((_mesh_distance(features, p_model) < 3e-4)
                               & (_mesh_distance(part_mesh("motor_cap_1", 1), p_model) > 2e-3)).sum())
            assert on_features > 100, on_features
            # a part resting on the table: its lowest point at z = 0 (stable poses of the v2 mesh)
            cam = json.loads((v2 / "test" / f"{t.scene_id:06d}" / "scene_camera.json").read_text())[str(t.im_id)]
            T_cw = np.eye(4)
            T_cw[:3, :3] = np.reshape(cam["cam_R_w2c"], (3, 3))
            T_cw[:3, 3] = np.asarray(cam["cam_t_w2c"]) * 1e-3
            z = trimesh.transform_points(ds.model_mesh(1).vertices, np.linalg.inv(T_cw) @ T)[:, 2]
            assert z.min() == pytest.approx(0.0, abs=1e-6)
    # models_info: only the symmetries the geometry has; each listed one is one, the half turns of
    # motor cap 1 are not (independent of the symmetry finder: surface distances of the moved mesh)
    assert len(ds.model_info(1)["symmetries_discrete"]) == 0
    from taskpose.estimators.verify import rotation_about

    m1 = ds.model_mesh(1)
    centre = 0.5 * (m1.bounds[0] + m1.bounds[1])
    for axis in np.eye(3):
        assert not _is_symmetry(m1, rotation_about(axis, np.pi, centre), tol=1.5e-3)
    sym = ds.model_info(4)["symmetries_discrete"]
    assert len(sym) == 1 and _is_symmetry(ds.model_mesh(4), sym[0])


def test_parts_version_must_match_to_resume_and_old_builds_are_version_1(clean, task_models, tmp_path):
    from taskpose.dataset.build import dataset_parts_version
    from taskpose.errors import InputError

    out = tmp_path / "old"
    shutil.copytree(clean, out)
    # a build made before versions existed: no parts_version anywhere; it is version 1 and is reused
    # by a version-1 build
    for f in (out / "dataset_info.json", out / ".build" / "config.json"):
        doc = json.loads(f.read_text())
        doc.pop("parts_version", None)
        doc.get("config", {}).pop("parts_version", None)
        f.write_text(json.dumps(doc))
    assert dataset_parts_version(out) == 1
    messages = []
    kw = dict(images_per_setting=1, seed=5, workers=1, parts=[PART, "motor_cap_1"], model_views=6,
              noise=NOISELESS, task_models=task_models, progress=False)
    build_dataset(out, log=messages.append, parts_version=1, **kw)
    assert "reusing" in messages[0]
    (out / "dataset_info.json").unlink()
    with pytest.raises(InputError, match="another configuration"):
        build_dataset(out, log=lambda *a: None, parts_version=2, **kw)
    with pytest.raises(InputError, match="unknown parts version"):
        build_dataset(tmp_path / "bad", log=lambda *a: None, parts_version=3, **kw)
    (out / "dataset_info.json").write_text(json.dumps({"config": {}, "parts_version": 7}))
    with pytest.raises(InputError, match="unknown parts version 7"):
        dataset_parts_version(out)
    assert dataset_parts_version(tmp_path / "no_dataset") is None


def test_cli_build_parts_version(tmp_path, task_models, capsys):
    out = tmp_path / "ds"
    args = ["dataset", "build", "-o", str(out), "--images-per-setting", "1", "--parts", "faceplate",
            "--model-views", "4", "--workers", "1", "--task-models", str(task_models), "--seed", "3",
            "--parts-version", "2"]
    assert main(args) == 0
    assert "(parts version 2)" in capsys.readouterr().out
    assert json.loads((out / "dataset_info.json").read_text())["parts_version"] == 2
    assert main(["dataset", "info", str(out)]) == 0
    assert "parts version 2" in capsys.readouterr().out
    assert main(args[:-1] + ["3"]) == 2
    assert "unknown parts version 3" in capsys.readouterr().err
