"""``taskpose fit`` and ``taskpose predict``, in process, on small synthetic files."""
import numpy as np
import pytest

from taskpose.cli import main
from taskpose.files import sha256_file
from taskpose.samples import write_samples
from taskpose.success import SuccessModel
from taskpose.success.synthetic import SyntheticSuccess, plot_slices, sample_synthetic
from taskpose.tasks import load_task


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    samples = sample_synthetic("task3", 600, rng=0)
    write_samples(root / "s.csv", samples)
    return root, samples


def test_fit_then_predict(files, capsys):
    root, samples = files
    assert main(["fit", str(root / "s.csv"), "-o", str(root / "m.npz"), "--task", "task3", "--seed", "3"]) == 0
    out = capsys.readouterr()
    assert "bandwidth:" in out.out and "LOO log-likelihood" in out.out and "iteration" in out.err
    model = SuccessModel.load(root / "m.npz")
    meta = model.metadata_
    assert meta["sample_sha256"] == sha256_file(root / "s.csv") and meta["n_samples"] == 600
    assert meta["task"] == "task3" and meta["task_sha256"] == load_task("task3").sha256 and meta["seed"] == 3
    assert meta["setup"] == "synthetic" and not meta["limits_from_data"]
    np.testing.assert_array_equal(model.limits_, load_task("task3").limits)

    poses = np.array([[0, 0, 0, 0, 0, 0], [0.001, 0.0, 0.0, 0.0, 0.0, 0.05], [0.02, 0, 0, 0, 0, 0]])
    np.savetxt(root / "poses.txt", poses)
    assert main(["predict", str(root / "m.npz"), str(root / "poses.txt")]) == 0
    printed = np.array(capsys.readouterr().out.split(), dtype=float)
    np.testing.assert_allclose(printed, model.predict_proba(poses), atol=1e-6)
    assert printed[2] == 0.0       # beyond the tx limit
    assert main(["predict", str(root / "m.npz"), str(root / "poses.txt"), "-o", str(root / "p.csv")]) == 0
    table = np.loadtxt(root / "p.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 6], model.predict_proba(poses), rtol=1e-15)


def test_fit_with_limits_and_fixed_bandwidth(files, capsys):
    root, _ = files
    lim = ";".join(f"{lo},{hi}" for lo, hi in load_task("task3").limits)
    assert main(["fit", str(root / "s.csv"), "-o", str(root / "m2.npz"), f"--limits={lim}",
                 "--bandwidth", "0.002,0.001,0.001,0.01,0.01,0.01"]) == 0
    model = SuccessModel.load(root / "m2.npz")
    np.testing.assert_allclose(model.bandwidth_, [0.002, 0.001, 0.001, 0.01, 0.01, 0.01])
    assert model.fit_info_["searched"] is False


@pytest.mark.parametrize("argv,match", [
    (["--bandwidth", "0.1,0,0.1,0.1,0.1,0.1"], "positive"),
    (["--limits", "0,1;0,1"], "6 'lo,hi' pairs"),
])
def test_fit_bad_arguments_exit_2(files, capsys, argv, match):
    root, _ = files
    assert main(["fit", str(root / "s.csv"), "-o", str(root / "bad.npz")] + argv) == 2
    assert match in capsys.readouterr().err
    assert not (root / "bad.npz").exists()


def test_predict_foreign_model_exit_2(files, capsys, tmp_path):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    np.savetxt(tmp_path / "p.txt", np.zeros((1, 6)))
    assert main(["predict", str(tmp_path / "x.npz"), str(tmp_path / "p.txt")]) == 2
    assert "not a taskpose model" in capsys.readouterr().err


def test_synthetic_success_and_slices(tmp_path):
    lim = load_task("task3").limits
    truth = SyntheticSuccess(lim)
    assert truth(np.zeros((1, 6)))[0] > 0.999
    edge = np.zeros((1, 6))
    edge[0, 1] = lim[1, 1]
    assert truth(edge)[0] < 0.5
    outside = np.zeros((1, 6))
    outside[0, 0] = lim[0, 1] * 1.1
    assert truth(outside)[0] == 0.0
    s = sample_synthetic("task3", 400, rng=1)
    np.testing.assert_array_equal(s.theta, sample_synthetic("task3", 400, rng=1).theta)   # seeded
    assert np.all((s.theta >= lim[:, 0]) & (s.theta <= lim[:, 1]))
    model = SuccessModel(bandwidth=(lim[:, 1] - lim[:, 0]) * 0.1, limits=lim).fit(s.theta, s.y)
    plot_slices(model, tmp_path / "slices.png", truth=truth)
    assert (tmp_path / "slices.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_writes_model_plot_and_samples(tmp_path):
    from taskpose.success.synthetic import demo

    lines = []
    result = demo(tmp_path, n=500, seed=2, log=lines.append)
    assert result["model"].is_file() and result["plot"].is_file() and result["samples"].is_file()
    again = SuccessModel.load(result["model"])
    np.testing.assert_array_equal(again.bandwidth_, result["bandwidth"])
    assert again.metadata_["diagnostics"]["loo_brier"] < 0.25
    assert any("LOO log-likelihood" in line for line in lines)


def test_fit_sample_file_is_what_the_command_saves(files, tmp_path):
    from taskpose.success.fitting import fit_sample_file

    root, _ = files
    told = []
    model = fit_sample_file(root / "s.csv", task="task3", seed=3, log=told.append)
    assert main(["fit", str(root / "s.csv"), "-o", str(tmp_path / "m.npz"), "--task", "task3", "--seed", "3"]) == 0
    saved = SuccessModel.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(model.bandwidth_, saved.bandwidth_)
    same = ("sample_sha256", "task", "task_sha256", "task_sampling_sha256", "setup", "seed", "design")
    assert {k: model.metadata_[k] for k in same} == {k: saved.metadata_[k] for k in same}
    assert model.metadata_["diagnostics"]["loo_brier"] == saved.metadata_["diagnostics"]["loo_brier"]
    assert told == [f"600 samples ({int(model.y_.sum())} successes) from {root / 's.csv'}"]
