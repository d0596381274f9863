"""Every registered estimator end to end on rendered scenes: contract, determinism, accuracy, empty scenes.

The scenes are ray-cast depth images of a part (0.5 mm noise); the model is
fused from views of the upper hemisphere, like the dataset's reconstructions.
Accuracy is measured with ADI (closest-point distance) because the parts look
the same after a half turn when seen from above.
"""
import numpy as np
import pytest

from estimator_synth import adi, fused_model_cloud, model_cloud, random_pose, render_scene
from taskpose.cloud import PointCloud
from taskpose.estimators import PoseEstimate, estimator_class, get_estimator
from taskpose.estimators.base import builtin_estimators
from taskpose.estimators.stage import CorrespondenceEstimator
from taskpose.se3 import is_rigid

BUILTIN = builtin_estimators()
CORRESPONDENCE = [n for n in BUILTIN if issubclass(estimator_class(n), CorrespondenceEstimator)]
EASY = BUILTIN  # this image's SHOT matches hold enough inliers for every method


@pytest.fixture(scope="module")
def part():
    _, mesh = model_cloud("motor_cap_1", spacing=0.002)
    return mesh, fused_model_cloud(mesh), float(np.linalg.norm(mesh.extents))


@pytest.fixture(scope="module")
def fitted(part):
    mesh, model, diam = part
    return {name: get_estimator(name).fit(model, diameter=diam) for name in BUILTIN}


@pytest.mark.parametrize("name", BUILTIN)
def test_contract_on_a_rendered_scene(name, part, fitted):
    mesh, model, diam = part
    rng = np.random.default_rng(1)
    T = random_pose(rng, upright=True)
    scene, _ = render_scene(mesh, T, rng)
    est = fitted[name]
    r1, r2 = est.estimate(scene), est.estimate(scene)
    assert isinstance(r1, PoseEstimate) and r1.time_s > 0
    assert r1.ok, r1.failure
    assert is_rigid(r1.T_sensor_model) and np.isfinite(r1.score)
    # same seed, same pose (Open3D's threaded reductions may differ in the last bits)
    np.testing.assert_allclose(r1.T_sensor_model, r2.T_sensor_model, rtol=0, atol=1e-9)
    assert r1.score == pytest.approx(r2.score, abs=1e-9)
    if name in EASY:  # this image's SHOT matches hold enough inliers for the grouping methods
        assert adi(r1.T_sensor_model, T, model.points[::3]) < 0.05 * diam
    if name in CORRESPONDENCE:  # the shared verification ran, and never lowered the support of the method's pose
        assert r1.extras["verify_support"] >= r1.extras["verify_support_unverified"] > 0
    # no valid depth: a failed estimate with the reason, not an exception
    empty = est.estimate(PointCloud(np.zeros((100, 3))))
    assert not empty.ok and "no valid depth" in empty.failure


@pytest.mark.slow
@pytest.mark.parametrize("name,verify", [(n, True) for n in BUILTIN] + [(n, False) for n in CORRESPONDENCE])
def test_success_rate_and_empty_scenes(name, verify, part, fitted):
    """Regression floor of the success rate over 6 scenes; scores drop without the object.

    Measured with this feature stage (SHOT, support radius 0.125 x the bounding-box
    diagonal, cropped single-part scenes), ADI below 5 % of the diameter. With the
    default hypothesis verification (``verify=True``; the methods offer it their
    next-best RANSAC hypotheses, clusters or peaks): ransac and gc 6 of 6, the others
    5. Without it (the methods as their sources describe them): ransac, nnsr, hg, gc
    and si 5, st 3 (two of its poses were the part upside down). Before SI's voting
    followed its authors' scheme and NNSR's ratio was taken model to scene with a
    RANSAC fit, both found 0. The sixth scene (25 true matches in 1260) defeats all
    but ransac and gc with verification. The median score without the object was
    lower for every method.
    """
    mesh, model, diam = part
    if verify:
        floor = {"c2f": 6, "ppf": 5, "fpfh": 5, "gc": 6, "hg": 5, "ransac": 6, "st": 5, "si": 5, "nnsr": 5}[name]
        est = fitted[name]
    else:
        floor = {"gc": 5, "hg": 5, "ransac": 5, "st": 3, "si": 5, "nnsr": 5}[name]
        est = get_estimator(name, verify=False).fit(model, diameter=diam)
    hits, with_obj, without = 0, [], []
    other = model_cloud("faceplate", spacing=0.002)[1]
    for trial in range(6):
        rng = np.random.default_rng(50 + trial)
        T = random_pose(rng, upright=True)
        scene, _ = render_scene(mesh, T, rng)
        r = est.estimate(scene)
        hits += r.ok and adi(r.T_sensor_model, T, model.points[::3]) < 0.05 * diam
        with_obj.append(r.score if r.ok else 0.0)
        decoy, _ = render_scene(other, T, rng)  # another part at the same place
        r0 = est.estimate(decoy)
        without.append(r0.score if r0.ok else 0.0)
    assert hits >= floor
    assert np.median(without) < np.median(with_obj)
