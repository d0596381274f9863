"""run_estimation and `taskpose estimate`: BOP CSV, resume, failures with reasons, bad input."""
import shutil
from pathlib import Path

import numpy as np
import pytest

from taskpose.cli import main
from taskpose.dataset import load_dataset
from taskpose.estimators import Estimator, register_estimator
from taskpose.estimators.run import run_estimation
from taskpose.results import failures_path, format_result_row, read_done
from taskpose.results import read_bop_csv

TINY = Path(__file__).parent / "fixtures" / "bop_tiny"


class Oracle(Estimator):
    """Returns the ground truth read from the dataset it was given (a test double)."""

    calls = []

    def __init__(self, *, root=None, shift=0.0, seed=None):
        self.root, self.shift, self.seed = root, shift, seed

    def _fit(self, model):
        self.ds_ = load_dataset(self.root)

    def _estimate(self, scene, rng):
        # the scene's centroid gives away which image it is: pick the GT of the nearest
        T = self.ds_.gt(1, 0)[0].T_sensor_model.copy()
        T[0, 3] += self.shift
        Oracle.calls.append(len(scene))
        return T, 0.75, {}


class Raises(Estimator):
    def __init__(self, *, seed=None):
        self.seed = seed

    def _fit(self, model):
        pass

    def _estimate(self, scene, rng):
        raise ZeroDivisionError("plugin bug")


class NotRigid:
    """A plugin that does not subclass Estimator and returns a bare matrix."""

    def fit(self, model, **info):
        return self

    def estimate(self, scene):
        return np.diag([2.0, 1.0, 1.0, 1.0])


register_estimator("oracle-test", Oracle)
register_estimator("raises-test", Raises)
register_estimator("notrigid-test", NotRigid)


@pytest.fixture
def tiny(tmp_path):
    dst = tmp_path / "bop_tiny"
    shutil.copytree(TINY, dst)
    return dst


def test_result_row_format():
    T = np.eye(4)
    T[:3, 3] = [0.001, -0.5, 0.25]
    row = format_result_row(1, 2, 3, 0.5, T, 0.25)
    cells = row.strip().split(",")
    assert cells[:4] == ["1", "2", "3", "0.5"]
    assert [float(v) for v in cells[4].split()] == [1, 0, 0, 0, 1, 0, 0, 0, 1]
    np.testing.assert_allclose([float(v) for v in cells[5].split()], [1.0, -500.0, 250.0])  # mm
    assert float(cells[6]) == 0.25


def test_run_writes_bop_csv_readable_by_the_evaluation(tiny):
    out = tiny / "res" / "oracle.csv"
    s = run_estimation(tiny, "oracle-test", out, workers=1, params={"root": str(tiny)})
    assert (s.estimated, s.failed, s.skipped) == (2, 0, 0)
    res = read_bop_csv(out)
    assert sorted(e.key for e in res.estimates) == [(1, 0, 1), (1, 1, 1)]
    gt = load_dataset(tiny).gt(1, 0)[0].T_sensor_model
    for e in res.estimates:
        np.testing.assert_allclose(e.T_sensor_model, gt, atol=1e-6)
        assert e.score == pytest.approx(0.75) and e.time_s >= 0


def test_resume_skips_finished_images_and_tolerates_a_torn_line(tiny):
    out = tiny / "oracle.csv"
    targets = load_dataset(tiny).targets()
    run_estimation(tiny, "oracle-test", out, targets=targets[:1], workers=1, params={"root": str(tiny)})
    with open(out, "a") as fh:
        fh.write("1,1,1,0.5,1 0 0")  # a crash in the middle of a row
    Oracle.calls.clear()
    s = run_estimation(tiny, "oracle-test", out, workers=1, params={"root": str(tiny)})
    assert (s.estimated, s.skipped) == (1, 1) and len(Oracle.calls) == 1
    s = run_estimation(tiny, "oracle-test", out, workers=1, params={"root": str(tiny)})
    assert (s.estimated, s.failed, s.skipped) == (0, 0, 2)
    assert read_done(out) == {(1, 0, 1), (1, 1, 1)}
    lines = [ln for ln in out.read_text().splitlines() if not ln.startswith("#")]
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    assert len([ln for ln in lines[1:] if ln.count(",") == 6]) == 2


def test_failures_are_recorded_with_reasons_and_the_run_goes_on(tiny):
    from taskpose.dataset.types import Target

    out = tiny / "raises.csv"
    s = run_estimation(tiny, "raises-test", out, workers=1)
    assert (s.estimated, s.failed) == (0, 2)
    text = failures_path(out).read_text()
    assert "ZeroDivisionError: plugin bug" in text
    out2 = tiny / "notrigid.csv"
    s = run_estimation(tiny, "notrigid-test", out2, workers=1)
    assert s.failed == 2 and "non-rigid" in failures_path(out2).read_text()
    # object 2 of the tiny dataset is a 4-point cloud: too few points for a real method
    out3 = tiny / "gc.csv"
    s = run_estimation(tiny, "gc", out3, targets=[Target(1, 0, 2)], workers=1)
    assert s.failed == 1 and "fit failed" in failures_path(out3).read_text()
    assert "4 valid points" in failures_path(out3).read_text()


def test_scene_without_valid_depth_is_a_failure(tiny):
    import cv2

    depth = tiny / "test" / "000001" / "depth" / "000000.png"
    img = cv2.imread(str(depth), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(depth), np.zeros_like(img))
    out = tiny / "oracle.csv"
    s = run_estimation(tiny, "oracle-test", out, workers=1, params={"root": str(tiny)})
    assert (s.estimated, s.failed) == (1, 1)
    assert "no valid depth" in failures_path(out).read_text()


def test_crop_to_mask_gives_the_masked_points(tiny):
    Oracle.calls.clear()
    run_estimation(tiny, "oracle-test", tiny / "a.csv", workers=1, crop_to_mask=True, params={"root": str(tiny)})
    ds = load_dataset(tiny)
    assert Oracle.calls[0] == int(ds.mask_visib(1, 0, 0).sum())


def test_cli_estimate_in_process(tiny, capsys):
    out = tiny / "cli.csv"
    code = main(["estimate", "--dataset", str(tiny), "--method", "oracle-test", "-o", str(out), "--workers", "1",
                 "--params", f'{{"root": "{tiny}"}}'])
    assert code == 0 and "2 poses" in capsys.readouterr().err
    assert len(read_bop_csv(out).estimates) == 2
    assert main(["estimate", "--dataset", str(tiny), "--method", "nope", "-o", str(out)]) == 2
    assert "unknown estimator" in capsys.readouterr().err
    assert main(["estimate", "--dataset", str(tiny), "--method", "gc", "-o", str(out), "--params", "[1]"]) == 2


def test_refine_icp_keeps_a_correct_pose(tiny):
    out = tiny / "icp.csv"
    run_estimation(tiny, "oracle-test", out, workers=1, refine="icp", params={"root": str(tiny), "shift": 0.002},
                   targets=load_dataset(tiny).targets()[:1])
    e = read_bop_csv(out).estimates[0]
    gt = load_dataset(tiny).gt(1, 0)[0].T_sensor_model
    # the 2 mm shift along x is within the cube's face: point-to-plane ICP may keep it, but never worsens depth
    assert abs(e.T_sensor_model[2, 3] - gt[2, 3]) < 1e-3
    assert np.linalg.norm(e.T_sensor_model[:3, 3] - gt[:3, 3]) <= 0.0025


def test_worker_processes_give_the_same_rows_as_in_process(tiny):
    a, b = tiny / "one.csv", tiny / "two.csv"
    run_estimation(tiny, "taskpose.estimators.ransac:RansacEstimator", a, workers=1)
    run_estimation(tiny, "taskpose.estimators.ransac:RansacEstimator", b, workers=2)

    def rows(p):
        done = {}
        for e in read_bop_csv(p).estimates:
            done[e.key] = (round(e.score, 6), np.round(e.T_sensor_model, 6).tolist())
        rows = [ln for ln in failures_path(p).read_text().splitlines() if not ln.startswith("#")]
        return done, sorted(rows[1:])

    ra, rb = rows(a), rows(b)
    assert len(ra[0]) + len(ra[1]) == 2
    assert ra[0] == rb[0] and [r.rsplit(",", 1)[0] for r in ra[1]] == [r.rsplit(",", 1)[0] for r in rb[1]]


def test_plugins_without_the_base_class_can_be_refined(tiny):
    out = tiny / "plain.csv"
    s = run_estimation(tiny, "plainoracle-test", out, workers=1, refine="icp", targets=load_dataset(tiny).targets()[:1])
    assert s.estimated == 1, failures_path(out).read_text()


class PlainOracle:
    """Duck-typed plugin: fit/estimate only, returns a PoseEstimate-free 4x4."""

    def fit(self, model, **info):
        self.T = load_dataset(TINY).gt(1, 0)[0].T_sensor_model
        return self

    def estimate(self, scene):
        return self.T


register_estimator("plainoracle-test", PlainOracle)


def test_feature_cache_is_shared_between_methods_and_gives_the_same_poses(tiny):
    cache = tiny / "feature_cache"
    plain, cached_a, cached_b = tiny / "p.csv", tiny / "a.csv", tiny / "b.csv"
    run_estimation(tiny, "gc", plain, workers=1, crop_to_mask=True)
    run_estimation(tiny, "gc", cached_a, workers=1, crop_to_mask=True, feature_cache=cache)
    n_files = len(list(cache.glob("*.npz")))
    run_estimation(tiny, "hg", cached_b, workers=1, crop_to_mask=True, feature_cache=cache)
    assert n_files >= 1 and len(list(cache.glob("*.npz"))) == n_files  # hg reused gc's scene features

    def poses(p):
        return {e.key: np.round(e.T_sensor_model, 6).tolist() for e in read_bop_csv(p).estimates}

    assert len(poses(plain)) == 2 and poses(plain) == poses(cached_a)


def test_each_object_is_fitted_once_per_cache_and_refitted_when_its_model_changes(tiny, tmp_path):
    from taskpose.dataset.ply import read_ply, write_ply
    from taskpose.estimators.run import EstimatorCache

    cache = EstimatorCache()
    run_estimation(tiny, "gc", tiny / "a.csv", workers=1, cache=cache)
    copy = tmp_path / "copy"
    shutil.copytree(tiny, copy)  # another load, another path, the same models: the fits are shared
    run_estimation(copy, "gc", copy / "b.csv", workers=1, cache=cache)
    info = cache.info()
    assert info["fits_by"] == {"gc:1": 1}  # object 2 is not a target (and would fail)
    assert info["hits"] >= 3 and info["fit_s"] > 0
    # a rewritten model of object 1 gets its own fit
    ply = copy / "models" / "obj_000001.ply"
    m = read_ply(ply)
    write_ply(ply, m.vertices * 1.01, m.normals, m.colors, m.faces)
    run_estimation(copy, "gc", copy / "c.csv", workers=1, cache=cache)
    assert cache.info()["fits_by"] == {"gc:1": 2}
    # a different parameter is a different estimator
    run_estimation(tiny, "gc", tiny / "d.csv", workers=1, params={"seed": 1}, cache=cache)
    assert cache.info()["fits_by"] == {"gc:1": 3}
    cache.clear()
    assert cache.info()["fits"] == 0


def test_a_run_without_a_cache_keeps_nothing_in_the_process(tiny):
    from taskpose.estimators.run import EstimatorCache
    from taskpose.parallel import InProcessExecutor, worker_state

    with pytest.raises(RuntimeError, match="executor"):
        worker_state()  # the caller's process holds no worker state
    run_estimation(tiny, "gc", tiny / "a.csv", workers=1)
    fresh = EstimatorCache()
    run_estimation(tiny, "gc", tiny / "b.csv", workers=1, cache=fresh)
    assert fresh.info()["fits_by"] == {"gc:1": 1}  # nothing was left over from the first run
    with InProcessExecutor() as ex:  # a borrowed executor: its state keeps the fits between runs
        run_estimation(tiny, "gc", tiny / "c.csv", executor=ex)
        run_estimation(tiny, "gc", tiny / "d.csv", executor=ex)
        (info,) = [r for _, r in ex.map(_cache_info, [0])]
    assert info["fits_by"] == {"gc:1": 1} and info["hits"] >= 3


def _cache_info(_):
    from taskpose.estimators.run import estimator_cache_info

    return estimator_cache_info()
