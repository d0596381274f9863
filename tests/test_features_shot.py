"""SHOT and CSHOT against PCL 1.13's outputs, hand-computed cases and invariances."""
from pathlib import Path

import numpy as np
import pytest

from taskpose.errors import InputError
from taskpose.features import CSHOT_DIM, SHOT_DIM, cshot, radius_neighbors, shot, shot_lrf
from taskpose.se3 import phi

FIXTURES = Path(__file__).parent / "fixtures" / "pcl_shot"
NAMES = ["box_with_hole", "sphere_cap", "smooth_surface"]


def _fixture(name):
    z = np.load(FIXTURES / f"{name}.npz")
    return {k: z[k] for k in z.files}


def _smooth_surface(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.03, 0.03, (n, 2))
    z = 0.004 * np.sin(90 * xy[:, 0]) * np.cos(70 * xy[:, 1]) + 0.002 * xy[:, 0] * 40
    dzdx = 0.36 * np.cos(90 * xy[:, 0]) * np.cos(70 * xy[:, 1]) + 0.08
    dzdy = -0.28 * np.sin(90 * xy[:, 0]) * np.sin(70 * xy[:, 1])
    nrm = np.c_[-dzdx, -dzdy, np.ones(n)]
    return np.c_[xy, z], nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


# ---------------------------------------------------------------- PCL reference

@pytest.mark.parametrize("name", NAMES)
def test_shot_matches_pcl(name):
    f = _fixture(name)
    pts, nrm = f["points"].astype(np.float64), f["normals"].astype(np.float64)
    desc, lrf = shot(pts, nrm, f["keypoints"], float(f["radius"]), return_lrf=True)
    assert desc.shape == (len(f["keypoints"]), SHOT_DIM) and desc.dtype == np.float32
    ref_nan = np.isnan(f["shot"]).any(axis=1)
    np.testing.assert_array_equal(np.isnan(desc).any(axis=1), ref_nan)
    ok = ~ref_nan
    cos = (desc[ok] * f["shot"][ok]).sum(axis=1)
    assert np.median(cos) >= 0.99
    assert cos.min() > 0.95
    # The frames themselves, rows x, y, z, signs included.
    np.testing.assert_allclose(lrf[ok], f["lrf"][ok], atol=1e-4)
    np.testing.assert_array_equal(np.isnan(lrf).any(axis=(1, 2)), np.isnan(f["lrf"]).any(axis=(1, 2)))


@pytest.mark.parametrize("name", NAMES)
def test_cshot_matches_pcl(name):
    f = _fixture(name)
    desc = cshot(f["points"].astype(np.float64), f["normals"].astype(np.float64), f["colors"], f["keypoints"],
                 float(f["radius"]))
    assert desc.shape == (len(f["keypoints"]), CSHOT_DIM)
    ok = ~np.isnan(f["cshot"]).any(axis=1)
    np.testing.assert_array_equal(np.isnan(desc).any(axis=1), ~ok)
    cos = (desc[ok] * f["cshot"][ok]).sum(axis=1)
    assert np.median(cos) >= 0.99


def test_shot_lrf_alone_equals_shot_lrf():
    f = _fixture("sphere_cap")
    pts = f["points"].astype(np.float64)
    _, lrf = shot(pts, f["normals"], f["keypoints"], float(f["radius"]), return_lrf=True)
    np.testing.assert_array_equal(shot_lrf(pts, f["keypoints"], float(f["radius"])), lrf)


# ---------------------------------------------------------------- hand-computed cases

def test_planar_patch_histogram():
    """A uniform disk with normals along z: the documented histogram.

    PCL's interpolation is additive over the four axes. Every neighbour lies at
    elevation pi/2 (z = 0, counted in the lower half), so its cosine (1), azimuth (1)
    and radial (w_in + w_out) votes stay in lower volumes and only the elevation
    vote puts 0.5 into the upper one. Over a uniform disk (density 2u du, u = d/R) the
    radial weights average E[w_in] = 25/96 and E[w_out] = 59/96 (the innermost and
    outermost quarters vote only for themselves, with 1 - |offset|), so every azimuth
    sector holds lower-inner : lower-outer : upper-inner : upper-outer =
    (2.5/4 + 25/96) : (2.5 * 3/4 + 59/96) : 0.5/4 : 0.5 * 3/4 = 85 : 239 : 12 : 36,
    all in cosine bin 10 (normals along the LRF's z).
    """
    rng = np.random.default_rng(1)
    R = 0.01
    n = 60000
    pts = np.c_[rng.uniform(-R, R, (n, 2)), np.zeros(n)]
    pts = np.r_[[[0.0, 0.0, 0.0]], pts]
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    desc, lrf = shot(pts, nrm, [0], R, return_lrf=True)
    np.testing.assert_allclose(lrf[0, 2], [0, 0, 1], atol=1e-12)
    h = desc[0].astype(np.float64).reshape(32, 11)
    assert np.abs(h[:, :10]).max() < 1e-6
    # Volume v = 4 * azimuth sector + 2 * outer shell + upper half (PCL's layout).
    expected = np.tile([85.0, 12.0, 239.0, 36.0], 8)
    expected /= np.linalg.norm(expected)
    assert h[:, 10] @ expected > 0.9995
    per_kind = h[:, 10].reshape(8, 4).sum(axis=0)
    np.testing.assert_allclose(per_kind / per_kind[2], np.array([85, 12, 239, 36]) / 239, rtol=0.02)
    sectors = h[:, 10].reshape(8, 4).sum(axis=1)
    np.testing.assert_allclose(sectors / sectors.mean(), 1.0, atol=0.05)


def test_lrf_of_anisotropic_gaussian_is_principal_axes():
    rng = np.random.default_rng(2)
    R_true = phi([0, 0, 0, 0.4, -1.1, 0.7])[:3, :3]
    local = rng.normal(0, 1, (40000, 3)) * [0.004, 0.002, 0.001]
    pts = local @ R_true.T
    lrf = shot_lrf(pts, np.zeros((1, 3)), 0.03)[0]
    assert abs(lrf[0] @ R_true[:, 0]) > 0.999      # x: largest spread
    assert abs(lrf[1] @ R_true[:, 1]) > 0.999
    assert abs(lrf[2] @ R_true[:, 2]) > 0.999      # z: smallest spread
    np.testing.assert_allclose(lrf @ lrf.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(lrf) == pytest.approx(1.0)


def test_lrf_signs_follow_the_majority():
    # Points mostly on the +x, +z side of the principal axes: the signs must point there.
    rng = np.random.default_rng(3)
    local = rng.normal(0, 1, (5000, 3)) * [0.004, 0.002, 0.0005]
    local[:, 0] = np.abs(local[:, 0]) * np.where(rng.random(5000) < 0.8, 1, -1)
    local[:, 2] = np.abs(local[:, 2]) * np.where(rng.random(5000) < 0.8, 1, -1)
    lrf = shot_lrf(local, np.zeros((1, 3)), 0.03)[0]
    assert lrf[0, 0] > 0.99 and lrf[2, 2] > 0.99


@pytest.mark.parametrize("n_others, finite", [(4, False), (5, True)])
def test_fewer_than_five_neighbours_gives_nan(n_others, finite):
    rng = np.random.default_rng(4)
    centre = np.zeros((1, 3))
    near = rng.normal(0, 0.002, (n_others, 3))
    far = rng.uniform(0.5, 1.0, (50, 3))
    pts = np.r_[centre, near, far]
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    desc, lrf = shot(pts, nrm, [0], 0.01, return_lrf=True)
    assert np.isfinite(desc).all() == finite
    assert np.isfinite(lrf).all() == finite
    if not finite:
        assert np.isnan(desc).all() and np.isnan(lrf).all()


def test_keypoints_as_positions_equal_indices():
    pts, nrm = _smooth_surface()
    keys = np.arange(0, 3000, 97)
    a = shot(pts, nrm, keys, 0.008)
    b = shot(pts, nrm, pts[keys], 0.008)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("method", ["grid", "kdtree"])
def test_radius_neighbors_against_brute_force(method):
    rng = np.random.default_rng(5)
    pts = rng.uniform(0, 0.05, (800, 3))
    # Centres inside, at the edge of and far outside the points' box.
    centres = np.r_[rng.uniform(-0.01, 0.06, (40, 3)), [[1.0, 1.0, 1.0], [-1.0, 0.02, 0.02]]]
    indptr, idx = radius_neighbors(pts, centres, 0.01, method=method)
    assert indptr[0] == 0 and indptr[-1] == len(idx)
    for k in range(len(centres)):
        want = np.flatnonzero(np.linalg.norm(pts - centres[k], axis=1) <= 0.01)
        np.testing.assert_array_equal(np.sort(idx[indptr[k]:indptr[k + 1]]), want)


# ---------------------------------------------------------------- invariances

def test_rigid_motion_invariance():
    pts, nrm = _smooth_surface()
    keys = np.arange(0, 3000, 31)
    T = phi([0.3, -0.2, 0.8, 1.2, -0.4, 2.5])
    d0, l0 = shot(pts, nrm, keys, 0.01, return_lrf=True)
    d1, l1 = shot(pts @ T[:3, :3].T + T[:3, 3], nrm @ T[:3, :3].T, keys, 0.01, return_lrf=True)
    assert np.isfinite(d0).all()
    np.testing.assert_allclose(d1, d0, atol=1e-5)
    # The frames move with the cloud: rows rotate by R.
    np.testing.assert_allclose(l1, l0 @ T[:3, :3].T, atol=1e-6)
    c0 = cshot(pts, nrm, np.full((3000, 3), 128, np.uint8) + (pts * 2000).astype(np.uint8) % 100, keys, 0.01)
    c1 = cshot(pts @ T[:3, :3].T + T[:3, 3], nrm @ T[:3, :3].T,
               np.full((3000, 3), 128, np.uint8) + (pts * 2000).astype(np.uint8) % 100, keys, 0.01)
    np.testing.assert_allclose(c1, c0, atol=1e-5)


def test_mirror_is_not_invariant():
    pts, nrm = _smooth_surface()
    keys = np.arange(0, 3000, 31)
    M = np.diag([-1.0, 1.0, 1.0])
    d0 = shot(pts, nrm, keys, 0.01)
    d1 = shot(pts @ M, nrm @ M, keys, 0.01)
    cos = (d0 * d1).sum(axis=1)
    assert np.median(cos) < 0.9


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize("case, field", [
    ("empty", "points"), ("nan_point", "points"), ("normals_shape", "normals"), ("no_normals", "normals"),
    ("zero_radius", "radius"), ("nan_radius", "radius"), ("key_high", "keypoints"), ("key_negative", "keypoints"),
    ("key_shape", "keypoints"), ("key_float_1d", "keypoints"),
])
def test_bad_input_is_named(case, field):
    pts, nrm = _smooth_surface(200)
    args = dict(points=pts, normals=nrm, keypoints=[0, 1], radius=0.01)
    if case == "empty":
        args.update(points=np.zeros((0, 3)), normals=np.zeros((0, 3)), keypoints=np.zeros(0, int))
    elif case == "nan_point":
        p = pts.copy()
        p[7, 1] = np.nan
        args.update(points=p)
    elif case == "normals_shape":
        args.update(normals=nrm[:-1])
    elif case == "no_normals":
        args.update(normals=None)
    elif case == "zero_radius":
        args.update(radius=0.0)
    elif case == "nan_radius":
        args.update(radius=float("nan"))
    elif case == "key_high":
        args.update(keypoints=[0, 200])
    elif case == "key_negative":
        args.update(keypoints=[-1])
    elif case == "key_shape":
        args.update(keypoints=np.zeros((2, 2)))
    elif case == "key_float_1d":
        args.update(keypoints=np.array([0.5, 1.0]))
    with pytest.raises(InputError) as info:
        shot(**args)
    assert info.value.field == field


def test_cshot_needs_matching_colours():
    pts, nrm = _smooth_surface(200)
    with pytest.raises(InputError, match="colors"):
        cshot(pts, nrm, np.zeros((199, 3), np.uint8), [0], 0.01)
    with pytest.raises(InputError, match="colors"):
        cshot(pts, nrm, None, [0], 0.01)


def test_no_keypoints_gives_empty_arrays():
    pts, nrm = _smooth_surface(200)
    d, l = shot(pts, nrm, np.zeros(0, int), 0.01, return_lrf=True)
    assert d.shape == (0, SHOT_DIM) and l.shape == (0, 3, 3)
