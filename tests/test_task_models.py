"""Task-model selection: one loader by file format, ``fit --estimator``, the dataset's index of models,
``--task-model`` in evaluate (against scoring by each model directly), old datasets."""
import csv
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from taskpose.cli import main
from taskpose.dataset import load_dataset
from taskpose.dataset.build import install_task_models
from taskpose.dataset.task_models import INDEX_NAME, build_index, write_index
from taskpose.errors import InputError
from taskpose.se3 import phi
from taskpose.success import (DEFAULT_ESTIMATOR, BoundaryModel, SuccessModel, load_task_model)
from taskpose.success.model import save_model_file
from taskpose.success.task_models import estimator_for_choice, model_file_name
from taskpose.tasks import load_task, save_task

TINY = Path(__file__).parent / "fixtures" / "bop_tiny"
TASK1 = load_task("task1")
EDGE = 0.004  # the fixture's task succeeds while |tx| < 4 mm


def _samples(n=600, seed=0):
    rng = np.random.default_rng(seed)
    lim = TASK1.limits
    theta = rng.uniform(lim[:, 0], lim[:, 1], (n, 6))
    return theta, (np.abs(theta[:, 0]) < EDGE).astype(int)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A soft nw (wide fixed bandwidth on tx) and a boundary model of the same samples, saved."""
    folder = tmp_path_factory.mktemp("models")
    theta, y = _samples()
    nw = SuccessModel(bandwidth=[0.003, 0.01, 0.01, 1.0, 1.0, 1.0], limits=TASK1.limits).fit(theta, y)
    bm = BoundaryModel(limits=TASK1.limits, n_starts=1, random_state=0).fit(theta, y)
    nw.save(folder / "task1.npz")
    bm.save(folder / "task1_boundary.npz")
    return folder, nw, bm


# ------------------------------------------------------------------ the loader
def test_the_loader_reads_each_format_into_its_class(models):
    folder, nw, bm = models
    q = np.random.default_rng(1).uniform(TASK1.limits[:, 0], TASK1.limits[:, 1], (50, 6))
    a, b = load_task_model(folder / "task1.npz"), load_task_model(folder / "task1_boundary.npz")
    assert type(a) is SuccessModel and type(b) is BoundaryModel
    np.testing.assert_array_equal(a.predict_proba(q), nw.predict_proba(q))
    np.testing.assert_array_equal(b.predict_proba(q), bm.predict_proba(q))
    with pytest.raises(InputError):  # the one-format reader refuses the other format; the loader does not
        SuccessModel.load(folder / "task1_boundary.npz")


def test_the_loader_refuses_an_unknown_format_naming_it(tmp_path):
    path = tmp_path / "other.npz"
    save_model_file(path, "taskpose.other_model", 1, {"format": "taskpose.other_model"}, params=np.zeros(3))
    with pytest.raises(InputError) as err:
        load_task_model(path)
    assert err.value.field == "format" and "taskpose.other_model" in str(err.value)
    assert "taskpose.success_model" in str(err.value) and "taskpose.boundary_model" in str(err.value)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    for bad in (tmp_path / "junk.npz", tmp_path / "missing.npz"):
        with pytest.raises(InputError):
            load_task_model(bad)


def test_choices_and_file_names():
    assert estimator_for_choice("paper") == "nw" and estimator_for_choice("default") == DEFAULT_ESTIMATOR
    assert estimator_for_choice("boundary") == "boundary"
    assert model_file_name("task3", "nw") == "task3.npz"
    assert model_file_name("task3", "boundary") == "task3_boundary.npz"
    with pytest.raises(InputError):
        estimator_for_choice("gp")


# ------------------------------------------------------------------ fit --estimator
def test_fit_estimator_boundary_writes_a_boundary_model_with_provenance(tmp_path, capsys):
    theta, y = _samples(250, seed=2)
    samples = tmp_path / "s.csv"
    samples.write_text("tx,ty,tz,rx,ry,rz,y\n"
                       + "".join(",".join(repr(float(v)) for v in t) + f",{c}\n" for t, c in zip(theta, y)))
    out = tmp_path / "b.npz"
    assert main(["fit", str(samples), "--task", "task1", "--estimator", "boundary", "--max-iter", "120",
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "boundary model: 12 faces" in text and "p at the canonical grasp" in text
    model = load_task_model(out)
    assert isinstance(model, BoundaryModel)
    meta = model.metadata_
    assert meta["task"] == "task1" and meta["task_sampling_sha256"] == TASK1.sampling_sha256
    assert len(meta["sample_sha256"]) == 64 and meta["sample_file"] == str(samples)
    # the same fit in the library: the CLI adds nothing but provenance
    direct = BoundaryModel(limits=TASK1.limits, random_state=0, max_iter=120).fit(theta, y)
    np.testing.assert_allclose(model.params_, direct.params_, rtol=0, atol=0)
    # predict reads it through the loader
    poses = tmp_path / "poses.csv"
    poses.write_text("0,0,0,0,0,0\n0.006,0,0,0,0,0\n")
    assert main(["predict", str(out), str(poses)]) == 0
    p = [float(v) for v in capsys.readouterr().out.split()]
    np.testing.assert_allclose(p, direct.predict_proba(np.array([[0, 0, 0, 0, 0, 0], [0.006, 0, 0, 0, 0, 0.0]])),
                               atol=1e-6)  # printed with 6 decimals
    # options of the nw estimator are refused for the boundary model; samples outside the limits too
    assert main(["fit", str(samples), "--task", "task1", "--estimator", "boundary", "--bandwidth", "0.01",
                 "-o", str(tmp_path / "x.npz")]) == 2
    assert "--bandwidth" in capsys.readouterr().err
    far = tmp_path / "far.csv"
    far.write_text(samples.read_text() + "0.5,0,0,0,0,0,1\n")
    assert main(["fit", str(far), "--task", "task1", "--estimator", "boundary", "-o", str(tmp_path / "x.npz")]) == 2
    assert "outside the task's sampling limits" in capsys.readouterr().err


def test_the_shipped_task_models_are_both_estimators_of_the_same_samples():
    from taskpose.dataset.build import default_task_models_dir
    from taskpose.files import sha256_file

    shipped = default_task_models_dir()
    for name in ("task1", "task2", "task3", "task4"):
        nw, bm = load_task_model(shipped / f"{name}.npz"), load_task_model(shipped / f"{name}_boundary.npz")
        assert isinstance(nw, SuccessModel) and isinstance(bm, BoundaryModel)
        assert bm.metadata_["sample_sha256"] == nw.metadata_["sample_sha256"] == sha256_file(
            shipped / f"{name}_samples.csv")
        assert bm.metadata_["task_sampling_sha256"] == load_task(name).sampling_sha256
        assert bm.metadata_["n_samples"] == nw.metadata_["n_samples"]
        # their held-out off-axis points: at least 200, 10 valid trials each, on this version of the task
        from taskpose.evaluation.offaxis import read_offaxis

        rows, meta = read_offaxis(shipped / f"{name}_offaxis.csv")
        assert len(rows) >= 200 and all(r["trials"] == 10 for r in rows)
        assert meta["sampling_sha256"] == load_task(name).sampling_sha256


# ------------------------------------------------------------------ the dataset's models
def test_install_task_models_writes_the_index_and_old_datasets_keep_working(models, tmp_path):
    folder, nw, bm = models
    report = install_task_models(tmp_path / "ds", [TASK1], folder)
    index = json.loads((tmp_path / "ds" / "tasks" / INDEX_NAME).read_text())
    assert report["task1"]["model"] == "task1.npz"
    assert index["tasks"]["task1"] == {"paper": "task1.npz", "default": model_file_name("task1", DEFAULT_ESTIMATOR),
                                       "nw": "task1.npz", "boundary": "task1_boundary.npz"}
    # a source with the paper's model only: that is also the default
    only = tmp_path / "only"
    only.mkdir()
    shutil.copy(folder / "task1.npz", only)
    install_task_models(tmp_path / "ds2", [TASK1], only)
    index = json.loads((tmp_path / "ds2" / "tasks" / INDEX_NAME).read_text())
    assert index["tasks"]["task1"] == {"paper": "task1.npz", "default": "task1.npz", "nw": "task1.npz"}
    # a file named as one estimator's holding another's is refused
    wrong = tmp_path / "wrong"
    wrong.mkdir()
    shutil.copy(folder / "task1.npz", wrong / "task1.npz")
    shutil.copy(folder / "task1.npz", wrong / "task1_boundary.npz")
    with pytest.raises(InputError) as err:
        build_index(wrong, ["task1"])
    assert err.value.field == "format" and "task1_boundary.npz" in str(err.value.path)


@pytest.fixture
def bop(models, tmp_path):
    """bop_tiny with task1, both its models and their index."""
    folder, nw, bm = models
    root = tmp_path / "ds"
    shutil.copytree(TINY, root)
    (root / "tasks").mkdir()
    shutil.copy(folder / "task1.npz", root / "tasks")
    shutil.copy(folder / "task1_boundary.npz", root / "tasks")
    save_task(replace(TASK1, model="task1.npz", path=None), root / "tasks" / "task1.json")
    write_index(root / "tasks", ["task1"])
    return root, nw, bm


def test_the_dataset_resolves_each_choice(bop):
    root, nw, bm = bop
    ds = load_dataset(root)
    assert set(ds.tasks()) == {"task1"}  # the index is not a task file
    files = {c: ds.task_model("task1", which=c).name for c in ("default", "paper", "nw", "boundary")}
    assert files == {"default": model_file_name("task1", DEFAULT_ESTIMATOR), "paper": "task1.npz", "nw": "task1.npz",
                     "boundary": "task1_boundary.npz"}
    assert ds.task_model("task1") == ds.task_model("task1", which="default")
    with pytest.raises(InputError):
        ds.task_model("task1", which="gp")
    # an old dataset: no index, one model, the paper's and the default
    (root / "tasks" / INDEX_NAME).unlink()
    ds = load_dataset(root)
    assert ds.task_model("task1").name == ds.task_model("task1", which="paper").name == "task1.npz"
    with pytest.raises(InputError) as err:
        ds.task_model("task1", which="boundary")
    assert "paper" in str(err.value)


def _results(tmp_path, offsets):
    """A results file with one estimate per image of bop_tiny, each shifted by tx = offsets[im_id]."""
    T0 = np.eye(4)
    T0[:3, 3] = [0, 0, 0.49]  # scene_gt of both images, object 1
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for im_id, dx in enumerate(offsets):
        T = T0 @ phi([dx, 0, 0, 0, 0, 0])
        lines.append(f"1,{im_id},1,1.0," + " ".join(f"{v:.9f}" for v in T[:3, :3].ravel()) + ","
                     + " ".join(f"{v:.6f}" for v in T[:3, 3] * 1000) + ",0.2")
    path = tmp_path / "shift.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _scores(out):
    return {int(r["im_id"]): float(r["p"]) for r in csv.DictReader(open(out / "scores.csv"))}


def test_task_model_choice_scores_with_that_model(bop, tmp_path, capsys):
    root, nw, bm = bop
    offsets = [0.0015, 0.0055]  # inside the success region, and beyond its edge at 4 mm
    res = _results(tmp_path, offsets)
    theta = np.array([[dx, 0, 0, 0, 0, 0] for dx in offsets])
    off = _offaxis_file(tmp_path / "off.csv")
    got, docs = {}, {}
    for choice in ("paper", "boundary", "default"):
        out = tmp_path / choice
        assert main(["evaluate", "--dataset", str(root), "--results", str(res), "-o", str(out), "--n-boot", "20",
                     "--no-figures", "--task-model", choice, "--offaxis", f"task1={off}"]) == 0
        got[choice] = _scores(out)
        docs[choice] = doc = json.loads((out / "summary.json").read_text())
        used = doc["scored_with"]["task1"]
        assert doc["parameters"]["task_model"] == choice and used["choice"] == choice
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["task_model"] == choice and manifest["scored_with"] == doc["scored_with"]
        assert f"scored with the {choice} task models" in capsys.readouterr().err
        assert main(["report", str(out), "-o", str(out / "r.html")]) == 0
        html = (out / "r.html").read_text()
        assert f"Scored with the <b>{choice}</b> task models" in html and used["file"] in html
    # each score is the chosen model's p at θ̂, exactly as scoring by that model directly
    for choice, model in (("paper", nw), ("boundary", bm)):
        np.testing.assert_allclose([got[choice][k] for k in range(2)], model.predict_proba(theta), rtol=1e-6,
                                   atol=1e-9)
    assert got["default"] == got["paper" if DEFAULT_ESTIMATOR == "nw" else "boundary"]
    # the expected direction: the boundary model's edge is steep where the soft nw smooths it out
    assert got["boundary"][0] > got["paper"][0] + 0.05 and got["boundary"][1] < got["paper"][1] - 0.05
    # the off-axis points are scored by the chosen model, and the boundary model's beside the paper's
    rows = list(csv.DictReader(line for line in off.open() if not line.startswith("#")))
    q = np.array([[float(r[a]) for a in ("tx", "ty", "tz", "rx", "ry", "rz")] for r in rows])
    n, k = (np.array([float(r[c]) for r in rows]) for c in ("trials", "successes"))

    def brier(model):
        p = model.predict_proba(q)
        return np.sum(k * (1 - p) ** 2 + (n - k) * p ** 2) / n.sum()

    assert docs["paper"]["offaxis"]["task1"]["brier"] == pytest.approx(brier(nw), rel=1e-9)
    assert docs["paper"]["offaxis"]["task1"]["scored_by_paper"] and docs["paper"]["offaxis"]["task1"]["paper"] is None
    assert docs["boundary"]["offaxis"]["task1"]["brier"] == pytest.approx(brier(bm), rel=1e-9)
    assert docs["boundary"]["offaxis"]["task1"]["paper"]["brier"] == pytest.approx(brier(nw), rel=1e-9)


def _offaxis_file(path):
    """Off-axis points of task1 whose outcomes follow the fixture's truth (|tx| < 4 mm succeeds)."""
    from taskpose.evaluation.offaxis import write_offaxis_csv
    from taskpose.tasks import AXES

    rng = np.random.default_rng(3)
    theta = rng.uniform(TASK1.limits[:, 0], TASK1.limits[:, 1], (40, 6))
    s = np.where(np.abs(theta[:, 0]) < EDGE, 10, 0)
    rows = [{"point": j, "source": "centred", "key": f"centred:{j}", **dict(zip(AXES, theta[j])), "trials": 10,
             "successes": int(s[j]), "invalid": 0, "rate": s[j] / 10, "ci_low": float("nan"),
             "ci_high": float("nan"), "p_model": 0.0} for j in range(40)]
    return write_offaxis_csv(path, rows, {"task": "task1", "sampling_sha256": TASK1.sampling_sha256})


def test_an_old_dataset_scores_with_its_only_model_and_refuses_another(bop, tmp_path, capsys):
    root, nw, bm = bop
    (root / "tasks" / INDEX_NAME).unlink()
    (root / "tasks" / "task1_boundary.npz").unlink()
    res = _results(tmp_path, [0.0015, 0.0055])
    out = tmp_path / "old"
    assert main(["evaluate", "--dataset", str(root), "--results", str(res), "-o", str(out), "--n-boot", "20",
                 "--no-figures"]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["scored_with"]["task1"]["estimator"] == "nw" and doc["scored_with"]["task1"]["file"] == "task1.npz"
    theta = np.array([[0.0015, 0, 0, 0, 0, 0], [0.0055, 0, 0, 0, 0, 0]])
    np.testing.assert_allclose([_scores(out)[k] for k in range(2)], nw.predict_proba(theta), rtol=1e-6, atol=1e-9)
    capsys.readouterr()
    assert main(["evaluate", "--dataset", str(root), "--results", str(res), "-o", str(tmp_path / "b"),
                 "--n-boot", "20", "--no-figures", "--task-model", "boundary"]) == 2
    assert "ships one model per task" in capsys.readouterr().err
    assert not (tmp_path / "b" / "summary.json").exists()


def test_the_authors_layout_fits_each_estimator_on_its_released_samples(tmp_path):
    root = tmp_path / "authors"
    shutil.copytree(Path(__file__).parent / "fixtures" / "authors_tiny", root)
    ds = load_dataset(root)
    name = next(iter(ds.tasks()))
    paper, boundary = ds.task_model(name, which="paper"), ds.task_model(name, which="boundary")
    assert isinstance(load_task_model(paper), SuccessModel) and isinstance(load_task_model(boundary), BoundaryModel)
    assert paper.name == "taskpose_model.npz" and boundary.name == "taskpose_boundary.npz"  # cached beside them
    assert ds.task_model(name) == (paper if DEFAULT_ESTIMATOR == "nw" else boundary)
