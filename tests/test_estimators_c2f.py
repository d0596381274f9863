"""The coarse-to-fine estimator (``c2f``): its pieces against brute force and analytic cases, the
version-2 parts' features seen by its depth verification, and its accuracy on rendered scenes.

Scenes are rendered as the dataset renders them (``dataset.render``, a simulated D415 at 848 x 480
with its noise model, the part resting on a table), so the verification sees what it sees there.
"""
import numpy as np
import pytest

from taskpose.cloud import PointCloud
from taskpose.dataset.surface import sample_mesh_cloud
from taskpose.dataset.camera import D415_848x480, depth_to_points
from taskpose.dataset.noise import apply_noise
from taskpose.dataset.render import Renderer, SceneObject
from taskpose.dataset.scenes import look_at
from taskpose.estimators import get_estimator
from taskpose.estimators.coarse_to_fine import (DepthView, VirtualCamera, depth_agreement, icp, pose_distance,
                                                render_depth)
from taskpose.estimators.verify import rotation_about
from taskpose.parts import part_mesh
from taskpose.se3 import is_rigid

PARTS = ("motor_cap_1", "motor_frame", "motor_cap_2", "faceplate")
#: the faceplate's own symmetry (models_info): the half turn about its y axis
SYMMETRIC_TURNS = {"faceplate": {"y"}}


def _rot(axis, deg):
    return rotation_about(axis, np.radians(deg), np.zeros(3))


# ------------------------------------------------------------------ rendered scenes
def _view(az_deg, el_deg, distance=0.55, target=(0.0, 0.0, 0.01)):
    az, el = np.radians(az_deg), np.radians(el_deg)
    eye = np.asarray(target) + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return look_at(eye, target)


def _render_scene(name, version=2, view=(30.0, 60.0), yaw_deg=0.0, seed=0):
    """A part resting on a table seen by the D415: ``(raw cloud (sensor frame), T_sensor_model, mesh)``."""
    import trimesh

    mesh = part_mesh(name, version)
    T_wm = _rot([0, 0, 1], yaw_deg)
    T_wm[2, 3] = -mesh.bounds[0, 2]  # resting on its lowest point
    table = trimesh.creation.box((1.0, 1.0, 0.03))
    table.apply_translation((0.0, 0.0, -0.015))
    camera = D415_848x480()
    T_ws = _view(*view)
    out = Renderer([SceneObject(mesh, T_wm, np.array([120, 120, 120]), 1, "part"),
                    SceneObject(table, np.eye(4), np.array([180, 180, 180]), 0, "table")]).render(camera, T_ws,
                                                                                                  color=False)
    depth = apply_noise(out.depth, out.cos_incidence, camera, np.random.default_rng(seed))
    p, _ = depth_to_points(depth, camera.K)
    return PointCloud(p), np.linalg.inv(T_ws) @ T_wm, mesh


def _fitted(mesh, name, version=2):
    model = sample_mesh_cloud(mesh.vertices, mesh.faces, spacing=1e-3, seed=0)
    diam = float(np.linalg.norm(mesh.extents))
    sym = [_rot([0, 1, 0], 180.0)] if name == "faceplate" else []
    return get_estimator("c2f").fit(model, diameter=diam, symmetries=sym), model, diam


@pytest.fixture(scope="module")
def scenes():
    """One rendered scene per version-2 part, its true pose and a fitted c2f."""
    out = {}
    for k, name in enumerate(PARTS):
        cloud, T, mesh = _render_scene(name, 2, view=(30.0 + 90.0 * k, 60.0), yaw_deg=25.0 * k, seed=k)
        est, model, diam = _fitted(mesh, name)
        out[name] = dict(cloud=cloud, T=T, mesh=mesh, est=est, model=model, diam=diam)
    return out


def _add(T, U, points):
    return float(np.linalg.norm(points @ T[:3, :3].T + T[:3, 3] - (points @ U[:3, :3].T + U[:3, 3]), axis=1).mean())


# ------------------------------------------------------------------ (a) the features are seen in depth
def _best_fit_agreement(est, sc, T):
    """The depth agreement of T after the estimator's own ICP stages: the best a hypothesis there can do."""
    _, U = est._refine(T, "icp", sc)
    return est._refine(U, "polish", sc)[0]


@pytest.mark.parametrize("name", PARTS)
def test_true_pose_outscores_its_half_turns_on_version_2(name, scenes):
    """Given the true pose and each half turn about the model's axes (not one of the part's symmetries),
    each refined by the method's ICP, the depth agreement prefers the true pose by a clear margin.

    Measured (these views): the half turn about z keeps 0.77-0.84 of the true pose's agreement on the
    version-2 caps and frame (version 1's ties, 0.99: the test below), the turns about x and y fall
    below zero; the faceplate's half turns about x and z keep 0.97 (its one-sided chamfers and holes).
    """
    s = scenes[name]
    est = s["est"]
    sc = est._scene(*est._prepare_raw(s["cloud"]))
    true = _best_fit_agreement(est, sc, s["T"])
    centre = 0.5 * (s["mesh"].bounds[0] + s["mesh"].bounds[1])
    for axis, label in zip(np.eye(3), "xyz"):
        if label in SYMMETRIC_TURNS.get(name, ()):
            continue
        flip = _best_fit_agreement(est, sc, s["T"] @ rotation_about(axis, np.pi, centre))
        assert flip < (0.985 if name == "faceplate" else 0.9) * true, (name, label, flip / true)


@pytest.mark.parametrize("name", ("motor_cap_1",))
def test_version_1_half_turn_about_z_ties(name):
    """The control: on version 1 (a 1 mm hole the only asymmetry) the same score cannot tell the half turn
    about z apart, so the margin above is the version-2 features' doing."""
    cloud, T, mesh = _render_scene(name, 1, view=(30.0, 60.0), yaw_deg=0.0, seed=0)
    est, _, _ = _fitted(mesh, name, version=1)
    sc = est._scene(*est._prepare_raw(cloud))
    true = _best_fit_agreement(est, sc, T)
    centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    flip = _best_fit_agreement(est, sc, T @ rotation_about([0, 0, 1], np.pi, centre))
    assert flip > 0.97 * true, flip / true  # measured 0.991


# ------------------------------------------------------------------ (b) accuracy on a fixed set
def test_c2f_within_its_claimed_accuracy_on_rendered_scenes(scenes):
    """Claimed: on single, unoccluded parts ADD < 0.1 d and, where right, millimetre and degree accuracy.

    Measured on these four scenes: te 0.03-0.07 mm, re 0.03-0.15 deg, score 0.78-0.92 (the dataset's
    design set: median 0.13 mm, 0.09 deg where right). The bounds are about 5x the worst.
    """
    for name, s in scenes.items():
        est = s["est"]
        r = est.estimate_raw(s["cloud"])
        assert r.ok, (name, r.failure)
        T, Tg = r.T_sensor_model, s["T"]
        assert is_rigid(T)
        te, re = pose_distance(T, Tg, est.symmetries_)
        assert te < 5e-4 and np.degrees(re) < 0.75, (name, te, np.degrees(re))
        pts = s["model"].points[::20]
        add = min(_add(T, Tg @ S, pts) for S in [np.eye(4), *est.symmetries_])
        assert add < 0.1 * s["diam"], name
        assert 0.5 < r.score <= 1.0
        assert set(r.extras["timing"]) >= {"view", "ppf", "coarse", "refine", "polish", "flips", "fine"}


def test_deterministic_for_a_seed(scenes):
    s = scenes["motor_frame"]
    r1, r2 = s["est"].estimate_raw(s["cloud"]), s["est"].estimate_raw(s["cloud"])
    np.testing.assert_array_equal(r1.T_sensor_model, r2.T_sensor_model)
    assert r1.score == r2.score


def test_degenerate_input_fails_with_a_reason(scenes):
    est = scenes["motor_cap_1"]["est"]
    r = est.estimate_raw(PointCloud(np.zeros((50, 3))))
    assert not r.ok and "no valid depth" in r.failure
    few = PointCloud(np.random.default_rng(0).normal(0, 0.01, (12, 3)) + [0, 0, 0.5])
    r = est.estimate_raw(few, "none")
    assert not r.ok and "at least 30 needed" in r.failure
    line = PointCloud(np.c_[np.linspace(-0.05, 0.05, 200), np.zeros(200), np.full(200, 0.5)])
    r = est.estimate_raw(line, "none")
    assert not r.ok and "line" in r.failure
    r = est.estimate(line)  # the same through Estimator.estimate
    assert not r.ok and "line" in r.failure


# ------------------------------------------------------------------ (c) the pieces
def _sphere(n=400, radius=0.02, centre=(0.0, 0.0, 0.3), seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(centre) + radius * d, d


@pytest.mark.parametrize("footprint", [0.0, 0.0015])
def test_render_depth_matches_a_brute_force_z_buffer(footprint):
    pts, nrm = _sphere()
    pts = np.vstack([pts, pts[:50] + [0.0, 0.0, 0.005]])  # points behind others in the same pixels
    nrm = np.vstack([nrm, nrm[:50]])
    f, c, size = 300.0, 20.0, 40
    cam = VirtualCamera(f, c, c, (size, size))
    pix, z, n = render_depth(np.eye(4), pts, nrm, cam, footprint=footprint)
    facing = np.einsum("ij,ij->i", pts, nrm) < 0
    half = 0.5 * footprint * f / pts[:, 2]
    uf, vf = f * pts[:, 0] / pts[:, 2] + c, f * pts[:, 1] / pts[:, 2] + c
    brute = {}
    for v in range(size):  # every pixel: the nearest front-facing point whose footprint square overlaps it
        for u in range(size):
            over = facing & (np.floor(uf - half) <= u) & (u <= np.floor(uf + half)) & (np.floor(vf - half) <= v) \
                & (v <= np.floor(vf + half))
            if over.any():
                i = np.flatnonzero(over)[np.argmin(pts[over, 2])]  # argmin: the first of equal depths
                brute[v * size + u] = (pts[i, 2], i)
    assert list(pix) == sorted(brute)
    np.testing.assert_array_equal(z, [brute[k][0] for k in sorted(brute)])
    np.testing.assert_array_equal(n, nrm[[brute[k][1] for k in sorted(brute)]])
    assert len(pix) > 100


def test_footprint_fills_a_sampled_surface_without_holes():
    """A square plate sampled every 1 mm, facing the sensor 0.4 m away, 0.9 mm pixels at that depth
    (a part nearer than the scene's median): points alone leave pixels empty where the grid and the
    pixels beat, 1 mm footprints cover every pixel inside the plate."""
    g = (np.arange(60) + 0.37) * 0.001 - 0.03
    xx, yy = np.meshgrid(g, g)
    pts = np.c_[xx.ravel(), yy.ravel(), np.full(xx.size, 0.4)]
    nrm = np.tile([0.0, 0.0, -1.0], (len(pts), 1))
    cam = VirtualCamera(0.4 / 0.0009, 40.0, 40.0, (80, 80))  # pixels finer than the sampling (a nearer part)
    inner = [(v, u) for v in range(80) for u in range(80)
             if abs((u + 0.5 - 40.0) / cam.f * 0.4) < 0.027 and abs((v + 0.5 - 40.0) / cam.f * 0.4) < 0.027]
    inner = {v * 80 + u for v, u in inner}
    bare = set(render_depth(np.eye(4), pts, nrm, cam)[0])
    filled = set(render_depth(np.eye(4), pts, nrm, cam, footprint=0.001)[0])
    assert len(inner - bare) > 0.01 * len(inner)  # the holes a point splat leaves
    assert inner <= filled


def test_depth_agreement_counts_each_case():
    """One pixel of each kind, scored by hand."""
    cam = VirtualCamera(100.0, 0.5, 0.5, (1, 6))
    rendered = (np.arange(6), np.full(6, 0.5), np.tile([0.0, 0.0, -1.0], (6, 1)))
    observed = np.array([0.5005, 0.503, 0.52, 0.0, 0.45, 0.52])
    normals = np.tile([0.0, 0.0, -1.0], (6, 1))
    normals[1] = [1.0, 0.0, 0.0]  # disagrees: half the credit
    background = np.array([False, False, False, False, False, True])
    score, counts = depth_agreement(rendered, observed, normals, tolerance=0.004, background=background)
    assert counts == {"rendered": 6, "explained": 2, "behind": 2, "missing": 1, "occluded": 1}
    assert score == pytest.approx(1.0 + 0.5 - 1.0 - 1.0 - 0.5)
    soft, _ = depth_agreement(rendered, observed, normals, tolerance=0.004, background=background, soft=True)
    assert soft == pytest.approx((1 - (0.0005 / 0.004) ** 2) + 0.5 * (1 - (0.003 / 0.004) ** 2) - 1.0 - 1.0 - 0.5)
    assert cam.shape == (1, 6)


def test_compiled_agreement_equals_the_reference(scenes):
    """DepthView.agreement (compiled, rendering as it goes) against render_depth + depth_agreement."""
    s = scenes["motor_cap_2"]
    est = s["est"]
    sc = est._scene(*est._prepare_raw(s["cloud"]))
    view = sc.view
    mp, mn = est.render_model_
    rng = np.random.default_rng(3)
    for k, soft in enumerate([False, True, False]):
        T = s["T"] @ rotation_about(rng.normal(size=3), rng.normal(0, 0.2), np.zeros(3))
        T[:3, 3] += rng.normal(0, 0.003, 3)
        got, gc = view.agreement(T, mp, mn, tolerance=0.004, soft=soft, footprint=0.001 * k)
        ref, rc = depth_agreement(render_depth(T, mp, mn, view.camera, footprint=0.001 * k), view.z, view.normals,
                                  tolerance=0.004, background=view.background, soft=soft)
        assert gc == rc
        assert got == pytest.approx(ref, rel=1e-12, abs=1e-9)
        assert gc["rendered"] > 1000


def test_icp_recovers_a_perturbed_pose_exactly_on_noise_free_data(scenes):
    """Analytic case: the scene is the model's front-facing points at T; from 3 mm and 3 degrees off,
    point-to-plane ICP lands on T (to the solver's precision)."""
    s = scenes["motor_frame"]
    mp, mn = s["est"].icp_model_
    T = s["T"]
    p = mp @ T[:3, :3].T + T[:3, 3]
    n = mn @ T[:3, :3].T
    front = np.einsum("ij,ij->i", n, p) < 0
    start = rotation_about([1.0, 2.0, 0.5], np.radians(3.0), p.mean(axis=0)) @ T
    start[:3, 3] += [0.002, -0.002, 0.001]
    U, n_in, rmse = icp(start, mp, mn, p[front], n[front], distances=(0.01, 0.005, 0.002), iterations=30)
    dt, dr = pose_distance(U, T)
    assert dt < 1e-6 and dr < 1e-6, (dt, dr)
    assert rmse < 1e-7 and n_in > 0.9 * front.sum()
    # with the wrong-sided scene normals nothing agrees: no step, the start comes back
    V, n0, r0 = icp(start, mp, mn, p[front], -n[front], distances=(0.01,))
    np.testing.assert_array_equal(V, start)
    assert n0 < 6 and r0 == np.inf


def test_projective_icp_refines_on_a_rendered_depth_image(scenes):
    s = scenes["motor_cap_1"]
    est = s["est"]
    sc = est._scene(*est._prepare_raw(s["cloud"]))
    T = s["T"]
    start = rotation_about([0.3, 1.0, 0.2], np.radians(2.0), T[:3, 3]) @ T
    start[:3, 3] += [0.0015, 0.001, -0.001]
    U, n_in, rmse = sc.view.icp(start, *est.icp_model_, distances=(0.006, 0.003), kernel=0.004, iterations=15)
    dt0, dr0 = pose_distance(start, T)
    dt, dr = pose_distance(U, T)
    assert dt < 0.3 * dt0 and dr < 0.3 * dr0, (dt, np.degrees(dr))
    assert n_in > 500 and rmse < 1e-3


def test_pose_distance_analytic_and_modulo_symmetry():
    A = np.eye(4)
    A[:3, 3] = [0.1, 0.2, 0.3]
    B = A @ _rot([0.0, 0.0, 1.0], 40.0)
    B[:3, 3] += [0.003, 0.0, -0.004]
    dt, dr = pose_distance(A, B)
    assert dt == pytest.approx(0.005) and np.degrees(dr) == pytest.approx(40.0)
    S = _rot([0.0, 1.0, 0.0], 180.0)
    dt, dr = pose_distance(A, A @ S)
    assert np.degrees(dr) == pytest.approx(180.0)
    assert pose_distance(A, A @ S, [S]) == pytest.approx((0.0, 0.0), abs=1e-7)


def test_virtual_camera_frames_the_points_at_the_pixel_size():
    pts, _ = _sphere(centre=(0.05, -0.02, 0.5))
    cam = VirtualCamera.for_points(pts, 0.001, margin_px=4)
    idx, inside = cam.pixels(pts)
    assert inside.all()
    assert cam.f * 0.001 == pytest.approx(float(np.median(pts[:, 2])))  # 1 mm per pixel at the median depth
    assert cam.shape[0] == pytest.approx(40 * 0.5 / np.median(pts[:, 2]) + 9, abs=3)


def test_observed_view_back_projects_its_own_points():
    """DepthView of a cloud: every occupied pixel holds depth near the points mapped to it, normals unit."""
    pts, _ = _sphere(n=4000)
    cam = VirtualCamera.for_points(pts, 0.001)
    view = DepthView(pts, cam, merge=0.003)
    idx, inside = cam.pixels(pts)
    occupied = view.z > 0
    assert occupied[idx[inside]].all() and occupied.sum() == len(set(idx[inside]))
    nearest = np.full(len(view.z), np.inf)
    np.minimum.at(nearest, idx[inside], pts[inside, 2])
    assert np.all(view.z[occupied] >= nearest[occupied] - 1e-12)
    assert np.all(view.z[occupied] <= nearest[occupied] + 0.003)
    # normals of the organised cloud against the sphere's own (towards the sensor): the silhouette's
    # pixels, without neighbours on both sides, may have none
    has = occupied & (np.linalg.norm(view.normals, axis=1) > 0.5)
    assert has.sum() > 0.8 * occupied.sum()
    truth = view.xyz[has] - [0.0, 0.0, 0.3]  # the outward normal of the visible front faces the sensor
    truth /= np.linalg.norm(truth, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", view.normals[has], truth)
    assert np.median(cos) > np.cos(np.radians(10.0)) and np.all(view.normals[has] @ [0, 0, 1.0] < 0.2)


# ------------------------------------------------------------------ the run's hook
def test_run_estimation_gives_estimate_raw_the_unprepared_cloud(tmp_path):
    """A method with ``estimate_raw`` gets the raw cloud of the image and prepares it itself."""
    import shutil
    from pathlib import Path

    from taskpose.dataset import load_dataset
    from taskpose.estimators import Estimator, PoseEstimate, register_estimator
    from taskpose.estimators.run import run_estimation

    seen = []

    class Raw(Estimator):
        def __init__(self, *, seed=None):
            self.seed = seed

        def _fit(self, model):
            pass

        def estimate_raw(self, cloud, scene_prep="table", plane_from=None):
            seen.append((len(cloud), scene_prep))
            return PoseEstimate(np.eye(4), 1.0, 0.01)

    register_estimator("raw-test", Raw)
    root = tmp_path / "bop_tiny"
    shutil.copytree(Path(__file__).parent / "fixtures" / "bop_tiny", root)
    ds = load_dataset(root)
    t = ds.targets()[0]
    run_estimation(ds, "raw-test", tmp_path / "r.csv", targets=[t], workers=1)
    assert seen and seen[0] == (len(ds.scene_cloud(t.scene_id, t.im_id)), "table")


# ------------------------------------------------------------------ speed-ups that must not change results
def test_pruned_window_search_equals_the_whole_window(scenes):
    """The projective ICP's ring-by-ring search with pruning associates as the whole window does:
    from perturbed starts, the same pose and inlier count."""
    rng = np.random.default_rng(5)
    for name in ("motor_cap_2", "motor_frame"):
        s = scenes[name]
        est = s["est"]
        sc = est._scene(*est._prepare_raw(s["cloud"]))
        for _ in range(2):
            start = s["T"] @ rotation_about(rng.normal(size=3), np.radians(4.0), np.zeros(3))
            start[:3, 3] += rng.normal(0, 0.004, 3)
            got = sc.view.icp(start, *est.icp_model_, distances=(0.008, 0.004), kernel=0.004, max_window=6)
            ref = sc.view.icp(start, *est.icp_model_, distances=(0.008, 0.004), kernel=0.004, max_window=6,
                              prune=False)
            np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-12)
            assert got[1] == ref[1] and got[1] > 500


def test_convergence_measures_the_parts_motion_not_the_steps_translation():
    """A step turning the part about its own centre moves the centre by nothing, one turning it about the
    sensor's origin 0.5 m away by |w| x 0.5 m: analytic cases of ``_converged``."""
    from taskpose.estimators.coarse_to_fine import _converged

    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.5]
    centre = np.zeros(3)
    w = np.array([0.0, 2e-4, 0.0])
    about_centre = np.concatenate([w, -np.cross(w, T[:3, 3])])  # t = -w x c: the centre stays
    about_origin = np.concatenate([w, np.zeros(3)])  # the centre moves by w x c: 0.1 mm
    assert _converged(about_centre, T, centre, 5e-4, 1e-5)
    assert not _converged(about_origin, T, centre, 5e-4, 1e-5)
    assert _converged(about_origin, T, centre, 5e-4, 1.01e-4)
    assert not _converged(about_centre, T, centre, 1e-4, 1e-5)  # the turn itself too large
