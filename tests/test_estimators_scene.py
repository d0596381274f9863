"""Scene preparation: the support plane and far range removed, the parts kept; off gives the raw cloud.

Truth is analytic: synthetic scenes of a plane (the table), a box and a 3 mm
plate on it, whose points are labelled by construction. The end-to-end check
ray-casts a part resting on a table, seen whole (no crop), as the dataset's
images are.
"""
import numpy as np
import pytest

from estimator_synth import K_DEFAULT, adi, fused_model_cloud, model_cloud
from taskpose.cloud import PointCloud
from taskpose.errors import InputError
from taskpose.estimators.scene import fit_support_plane, plane_distance, prepare_scene

# the camera 0.6 m above the table, looking down at 50 degrees of elevation
ELEV = np.radians(50.0)


def _sensor_from_table():
    """T_sensor_table: table frame z up (top at z = 0), camera 0.6 m away looking at its origin."""
    from taskpose.dataset.scenes import look_at

    eye = 0.6 * np.array([np.cos(ELEV), 0.0, np.sin(ELEV)])
    return np.linalg.inv(look_at(eye, np.zeros(3)))


def _grid(x0, x1, y0, y1, z, step):
    x, y = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])


def _synthetic(noise=0.0, seed=0):
    """Labelled points in the sensor frame: table, below-table, far, box (40 mm), plate (3 mm)."""
    rng = np.random.default_rng(seed)
    parts = {
        "table": _grid(-0.3, 0.3, -0.3, 0.3, 0.0, 0.002),
        "below": _grid(-0.1, 0.1, -0.1, 0.1, -0.05, 0.004),    # e.g. the floor seen past the edge
        "box_top": _grid(0.0, 0.06, 0.0, 0.04, 0.04, 0.001),
        "box_side": np.column_stack([np.full(400, 0.06), rng.uniform(0, 0.04, 400), rng.uniform(0.005, 0.04, 400)]),
        "plate_top": _grid(-0.15, -0.07, -0.05, 0.05, 0.003, 0.001),
    }
    T = _sensor_from_table()
    out = {}
    for name, p in parts.items():
        if noise and name == "table":
            p = p + np.column_stack([np.zeros((len(p), 2)), rng.normal(0, noise, len(p))])
        out[name] = p @ T[:3, :3].T + T[:3, 3]
    far = np.column_stack([rng.uniform(-0.5, 0.5, 300), rng.uniform(-0.5, 0.5, 300), rng.uniform(1.3, 2.0, 300)])
    out["far"] = far
    return out


def _cloud(parts):
    pts = np.concatenate(list(parts.values()))
    labels = np.concatenate([np.full(len(p), name) for name, p in parts.items()])
    return PointCloud(pts), labels


def _kept(prepared, parts):
    """How many points of each label survive (exact membership: no voxel thinning)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(prepared.cloud.points)
    return {name: int(np.isfinite(tree.query(p, distance_upper_bound=1e-9)[0]).sum()) for name, p in parts.items()}


def test_fit_support_plane_recovers_the_table():
    parts = _synthetic()
    cloud, _ = _cloud(parts)
    plane, inliers = fit_support_plane(cloud.points, seed=0)
    T = _sensor_from_table()
    n_true = T[:3, 2]                        # the table's z axis in the sensor frame
    d_true = -n_true @ T[:3, 3]
    assert plane[3] > 0                      # the sensor is on the positive side
    assert np.degrees(np.arccos(min(1.0, abs(plane[:3] @ n_true)))) < 0.05
    assert plane[:3] @ n_true > 0 and plane[3] == pytest.approx(d_true, abs=1e-5)
    assert inliers.sum() >= len(parts["table"])
    np.testing.assert_allclose(plane_distance(parts["box_top"], plane), 0.04, atol=1e-5)


def test_plane_band_far_side_and_range_removed_parts_kept():
    parts = _synthetic()
    cloud, _ = _cloud(parts)
    prep = prepare_scene(cloud, "table", voxel=None, seed=0)
    kept = _kept(prep, parts)
    assert kept["table"] == 0
    assert kept["below"] == 0
    assert kept["far"] == 0
    assert kept["box_top"] == len(parts["box_top"])
    assert kept["box_side"] == len(parts["box_side"])      # all of them 5 mm or more above the table
    assert kept["plate_top"] == len(parts["plate_top"])    # a 3 mm plate keeps its top face
    assert len(prep.cloud) == sum(kept.values())


def test_noisy_table_band_grows_but_parts_keep_their_top():
    parts = _synthetic(noise=0.001, seed=3)               # 1 mm depth noise on the table at 0.6 m
    cloud, _ = _cloud(parts)
    prep = prepare_scene(cloud, "table", voxel=None, seed=0)
    kept = _kept(prep, parts)
    # band = clip(3 sigma, 1.5 mm, 4 mm) = 3 mm: the 3-sigma tail of the table is left
    assert kept["table"] < 0.01 * len(parts["table"])
    assert kept["box_top"] == len(parts["box_top"])
    assert 0.0029 < prep.stats["band_max_used"] <= 0.004


def test_voxel_thinning_keeps_one_point_per_voxel():
    parts = _synthetic()
    cloud, _ = _cloud(parts)
    prep = prepare_scene(cloud, "table", voxel=0.002, seed=0)
    kept_exact = prepare_scene(cloud, "table", voxel=None, seed=0).cloud.points
    keys = np.unique(np.floor(kept_exact / 0.002).astype(np.int64), axis=0)
    assert len(prep.cloud) == len(keys)


def test_no_dominant_plane_keeps_everything():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(5000, 3))
    ball = 0.05 * v / np.linalg.norm(v, axis=1, keepdims=True) + [0.0, 0.0, 0.5]  # a sphere, no plane
    prep = prepare_scene(PointCloud(ball), "table", voxel=None)
    assert prep.plane is None and len(prep.cloud) == len(ball)


def test_option_off_gives_the_raw_cloud():
    parts = _synthetic()
    cloud, _ = _cloud(parts)
    prep = prepare_scene(cloud, "none")
    assert prep.cloud is cloud and prep.plane is None
    with pytest.raises(InputError, match="scene preparation"):
        prepare_scene(cloud, "tabel")


def test_run_estimation_scene_option():
    from taskpose.estimators.run import _scene, run_estimation

    parts = _synthetic()
    cloud, _ = _cloud(parts)

    class OneImage:
        def scene_cloud(self, scene_id, im_id, mask=None):
            return cloud if mask is None else cloud.select(mask)

        def gt(self, scene_id, im_id):
            from types import SimpleNamespace
            return [SimpleNamespace(obj_id=1)]

        def mask_visib(self, scene_id, im_id, k):
            return np.isin(np.arange(len(cloud)), np.arange(len(parts["table"]),
                                                            len(parts["table"]) + 200))  # points below the table

    raw, _ = _scene(OneImage(), 1, 0, 1, False, "none")
    assert raw is cloud
    prepared, t = _scene(OneImage(), 1, 0, 1, False, "table")
    assert len(prepared) < len(cloud) and t >= 0
    # a crop to a mask: the plane comes from the whole image, so the table points of the crop go
    crop, _ = _scene(OneImage(), 1, 0, 1, True, "table")
    assert len(crop) < 200
    with pytest.raises(InputError, match="scene preparation"):
        run_estimation(OneImage(), "ppf", "unused.csv", targets=[], scene_prep="bogus")


# ------------------------------------------------------------ end to end
def _render_on_table(mesh, T_table_model, T_sensor_table, rng, noise=0.0005, width=640, height=480):
    """Depth of a part resting on a 1.2 x 0.9 m table, the whole image, as a sensor-frame PointCloud."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    T_sm = T_sensor_table @ T_table_model
    v = (np.asarray(mesh.vertices) @ T_sm[:3, :3].T + T_sm[:3, 3]).astype(np.float32)
    scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)))
    quad = np.array([[-0.6, -0.45, 0], [0.6, -0.45, 0], [0.6, 0.45, 0], [-0.6, 0.45, 0]])
    q = (quad @ T_sensor_table[:3, :3].T + T_sensor_table[:3, 3]).astype(np.float32)
    scene.add_triangles(o3d.core.Tensor(q), o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)))
    rays = scene.create_rays_pinhole(o3d.core.Tensor(K_DEFAULT), o3d.core.Tensor(np.eye(4)), width, height)
    t = scene.cast_rays(rays)["t_hit"].numpy()
    d = rays.numpy()[..., 3:]
    ok = np.isfinite(t)
    pts = (d * t[..., None])[ok]
    pts = pts + rng.normal(0, noise, pts.shape) * (pts[:, 2:3] / np.linalg.norm(pts, axis=1, keepdims=True))
    return PointCloud(pts), T_sm


def test_rendered_part_on_a_table_found_by_ppf_or_fpfh():
    """About 10 s (PPF training, FPFH RANSAC): below the 20 s line of the slow marker."""
    from taskpose.estimators import get_estimator

    _, mesh = model_cloud("motor_cap_1", spacing=0.002)
    model = fused_model_cloud(mesh)
    diam = float(np.linalg.norm(mesh.extents))
    rng = np.random.default_rng(7)
    c, s = np.cos(0.7), np.sin(0.7)
    T_table_model = np.eye(4)
    T_table_model[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T_table_model[2, 3] = -mesh.bounds[0, 2]              # resting on the table top
    scene, T_gt = _render_on_table(mesh, T_table_model, _sensor_from_table(), rng)
    prep = prepare_scene(scene, "table")
    assert len(prep.cloud) < 0.2 * len(scene)             # the table was most of the image
    errors = {}
    for name in ("ppf", "fpfh"):
        est = get_estimator(name).fit(model, diameter=diam)
        r = est.estimate(prep.cloud)
        errors[name] = adi(r.T_sensor_model, T_gt, model.points[::3]) if r.ok else np.inf
    assert min(errors.values()) < 0.1 * diam, errors
