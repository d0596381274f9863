"""The active sampling design (issue 17): determinism, resume, limits, exploration, and its use to the model."""
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from taskpose.cli import main
from taskpose.errors import InputError
from taskpose.sampling.active import ActiveDesign, log_p_gradient, variance_reducing_batch
from taskpose.sampling.log import read_log
from taskpose.sampling.procedure import sample_displacement
from taskpose.sampling.runner import collect_samples, design_theta
from taskpose.success import BoundaryModel
from taskpose.success.synthetic import RegionSuccess
from taskpose.tasks import load_task

TASK1 = load_task("task1")
TASK3 = load_task("task3")    # asymmetric limits on four axes
SMALL = ActiveDesign(warm_start=40, batch=20, explore=0.25, pool=10)
#: A steep box: an edge at 0.85 of every limit, 0.05 limits soft (the validation study's steep product shape).
STEEP = ("product", [0.85] * 6, 0.05)


def _run(path, task=TASK1, n=100, design="active", active=SMALL, truth=STEEP, **kw):
    options = {"success": RegionSuccess.over(task, *truth)}
    return collect_samples(task, n, path, setup="scripted", setup_options=options, design=design,
                           active=active if design == "active" else None, progress=False, **kw)


def _rows(path):
    return [line for line in path.read_text().splitlines() if not line.startswith("#")]


# ------------------------------------------------------------------ the design's parameters
def test_blocks_and_exploration_slots():
    d = ActiveDesign(warm_start=30, batch=8, explore=0.25)
    assert d.block(0) == (-1, 0, 30) and d.block(29) == (-1, 0, 30)
    assert d.block(30) == (0, 30, 38) and d.block(45) == (1, 38, 46)
    assert [j for j in range(8) if d.exploring(j)] == [3, 7]          # evenly spread, 2 of 8
    for e, b in ((0.0, 10), (1.0, 10), (0.3, 10), (0.1, 100), (0.33, 7)):
        d = ActiveDesign(batch=b, explore=e)
        assert sum(d.exploring(j) for j in range(b)) == int(np.floor(e * b + 1e-9))


@pytest.mark.parametrize("kw,field", [({"warm_start": 0}, "warm_start"), ({"batch": -3}, "batch"),
                                      ({"explore": 1.5}, "explore"), ({"pool": 2.5}, "pool"),
                                      ({"batch": True}, "batch")])
def test_bad_parameters_are_input_errors(kw, field):
    with pytest.raises(InputError) as err:
        ActiveDesign(**kw)
    assert err.value.field == field


def test_the_command_states_the_library_defaults():
    from taskpose.cli.sample import _ACTIVE

    assert _ACTIVE == {k: getattr(ActiveDesign(), k) for k in _ACTIVE}


def test_design_parameters_only_with_the_active_design(tmp_path):
    with pytest.raises(InputError, match="centred"):
        collect_samples(TASK1, 5, tmp_path / "s.csv", setup="scripted", design="centred", active=SMALL,
                        progress=False)
    code = main(["sample", "--task", "task1", "-n", "5", "-o", str(tmp_path / "t.csv"), "--setup", "scripted",
                 "--batch", "10"])
    assert code == 2 and not (tmp_path / "t.csv").exists()


# ------------------------------------------------------------------ the proposals
@pytest.fixture(scope="module")
def fitted():
    """A boundary model on 400 centred draws of the steep box on task 3, its data and a pool."""
    truth = RegionSuccess.over(TASK3, *STEEP)
    rng = np.random.default_rng(8)
    theta = np.array([sample_displacement(TASK3.limits, rng, "centred") for _ in range(400)])
    y = (rng.random(400) < truth(theta)).astype(np.int8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        model = BoundaryModel(limits=TASK3.limits, n_starts=1, random_state=0).fit(theta, y)
    pool = np.array([sample_displacement(TASK3.limits, rng, "centred") for _ in range(60)])
    return model, theta, pool


def test_log_p_gradient_is_the_finite_difference(fitted):
    model, theta, _ = fitted
    p, grad = log_p_gradient(model, theta[:50])
    assert np.allclose(p, model.predict_proba(theta[:50]))
    x0, h = model.params_.copy(), 1e-6
    probe = BoundaryModel(limits=TASK3.limits)
    probe.limits_ = model.limits_
    numeric = np.empty_like(grad)
    for i in range(x0.size):
        logs = []
        for sign in (1, -1):
            x = x0.copy()
            x[i] += sign * h
            probe._set_params(x)
            logs.append(np.log(probe.predict_proba(theta[:50])))
        numeric[:, i] = (logs[0] - logs[1]) / (2 * h)
    assert np.allclose(grad, numeric, rtol=1e-5, atol=1e-7)


def _criterion(model, theta_data, pool, extra):
    """tr(I⁻¹ A) recomputed from scratch with the attempts ``extra`` (pool indices) added to the data."""
    from taskpose.sampling import active

    lim = model.limits_
    def rows(th, w=1.0):
        p, g = log_p_gradient(model, th)
        pc = np.clip(p, 1e-9, 1 - 1e-9)
        return g * np.sqrt(w * pc / (1 - pc))[:, None]
    V = rows(np.vstack([theta_data, pool[extra]]) if extra else theta_data)
    info = V.T @ V
    pts = np.array([np.eye(6)[k] * v for k in range(6) for v in lim[k]])
    Vl = rows(pts, model.limit_trials)
    info += Vl.T @ Vl
    F = model.alpha_.size
    info[np.arange(F, 7 * F), np.arange(F, 7 * F)] += 2 * model.penalty
    base = V[:len(theta_data)].T @ V[:len(theta_data)] + Vl.T @ Vl
    base[np.arange(F, 7 * F), np.arange(F, 7 * F)] += 2 * model.penalty
    info += np.eye(len(info)) * (active.RIDGE * np.trace(base) / len(info) + 1e-12)
    grid = np.vstack([np.outer(np.linspace(lim[k, 0], lim[k, 1], active.AXIS_POINTS), np.eye(6)[k])
                      for k in range(6)])
    A = 0
    for pts_, w in ((pool, 1 - active.AXIS_SHARE), (grid, active.AXIS_SHARE)):
        p, g = log_p_gradient(model, pts_)
        D = g * p[:, None]
        A = A + w * D.T @ D / len(pts_)
    return float(np.trace(np.linalg.solve(info, A)))


def test_each_pick_is_the_one_that_lowers_the_variance_most(fitted):
    """The rank-one updates against the criterion recomputed from scratch: the same greedy picks."""
    model, theta, pool = fitted
    picks = variance_reducing_batch(model, theta, pool, 4)
    assert len(set(picks)) == 4
    chosen = []
    for step in range(4):
        scores = [_criterion(model, theta, pool, chosen + [c]) if c not in chosen else np.inf
                  for c in range(len(pool))]
        chosen.append(int(np.argmin(scores)))
        assert chosen[-1] == picks[step], step
    # and the batch beats random batches of the same size
    rng = np.random.default_rng(0)
    best = _criterion(model, theta, pool, picks)
    assert all(best < _criterion(model, theta, pool, list(rng.choice(len(pool), 4, replace=False)))
               for _ in range(10))


# ------------------------------------------------------------------ what a run holds
def test_warm_start_is_the_centred_run_and_batches_keep_their_exploration_share(tmp_path):
    a = _run(tmp_path / "a.csv", n=120)
    _run(tmp_path / "c.csv", n=120, design="centred")
    # the warm start: the centred run's attempts, row for row
    assert _rows(tmp_path / "a.csv")[1:1 + SMALL.warm_start] == _rows(tmp_path / "c.csv")[1:1 + SMALL.warm_start]
    atts = a.attempts
    assert len(atts) == 120
    centred = np.array([design_theta(TASK1.limits, 0, k, "centred") for k in range(120)])
    theta = np.array([x.theta for x in atts])
    same = np.all(theta == centred, axis=1)
    for b in range(4):                                        # batches of 20 from attempt 40 on
        sl = slice(SMALL.warm_start + 20 * b, SMALL.warm_start + 20 * (b + 1))
        assert same[sl].sum() == 5, b                         # 25 % of 20: exactly the exploring slots
        assert [j for j in range(20) if same[sl][j]] == [3, 7, 11, 15, 19]
    # the model's picks are not the centred draws
    assert not same[SMALL.warm_start:].all()
    meta = read_log(tmp_path / "a.csv").meta
    assert meta["design"] == "active" and meta["design_batch"] == "20" and meta["design_explore"] == "0.25"
    assert meta["design_warm_start"] == "40" and meta["design_version"] == "1"
    assert meta["design_model"].startswith("boundary faces=12")


def test_proposals_stay_inside_the_limits_and_go_to_the_boundary(tmp_path):
    truth = RegionSuccess.over(TASK3, *STEEP)
    a = _run(tmp_path / "a.csv", task=TASK3, n=300)
    theta = np.array([x.theta for x in a.attempts])
    lim = TASK3.limits
    assert np.all((theta >= lim[:, 0]) & (theta <= lim[:, 1]))
    picked = np.array([not np.array_equal(t, design_theta(lim, 0, k, "centred")) for k, t in enumerate(theta)])
    assert picked[SMALL.warm_start:].sum() == 15 * (300 - SMALL.warm_start) // 20
    # the outcome's variance p(1 - p) under the truth, at the model's picks and at the centred design's draws
    p = truth(theta)
    rng = np.random.default_rng(3)
    ref = truth(np.array([sample_displacement(lim, rng, "centred") for _ in range(4000)]))
    assert np.mean(p[picked] * (1 - p[picked])) > 1.5 * np.mean(ref * (1 - ref))


def test_without_both_outcomes_the_batches_are_centred_draws(tmp_path):
    a = _run(tmp_path / "a.csv", n=90, truth=("product", [0.0] * 6, 0.01))   # every attempt fails
    assert a.n_success == 0
    theta = np.array([x.theta for x in a.attempts])
    assert np.array_equal(theta, np.array([design_theta(TASK1.limits, 0, k, "centred") for k in range(90)]))


# ------------------------------------------------------------------ determinism and resume
def test_same_seed_same_log_with_one_and_two_workers(tmp_path):
    _run(tmp_path / "a.csv", n=90, seed=4, workers=1)
    _run(tmp_path / "b.csv", n=90, seed=4, workers=2)
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
    _run(tmp_path / "c.csv", n=90, seed=5)
    assert _rows(tmp_path / "c.csv")[60:] != _rows(tmp_path / "a.csv")[60:]


class Boom(Exception):
    pass


class _Exploding:
    """The steep truth, raising at its ``at``-th call (in-process runs: a crash in the middle of a batch)."""

    def __init__(self, task, at):
        self.truth, self.at, self.calls = RegionSuccess.over(task, *STEEP), at, 0

    def __call__(self, theta):
        self.calls += 1
        if self.calls == self.at:
            raise Boom()
        return self.truth(theta)

    def __hash__(self):
        return id(self)


def test_resume_after_a_crash_mid_batch_is_the_uninterrupted_run(tmp_path):
    ref = tmp_path / "ref.csv"
    _run(ref, n=130, seed=2)
    path = tmp_path / "s.csv"
    with pytest.raises(Boom):
        collect_samples(TASK1, 130, path, setup="scripted", setup_options={"success": _Exploding(TASK1, 71)},
                        design="active", active=SMALL, seed=2, progress=False)
    assert len(read_log(path).attempts) == 70                  # in the middle of batch 1 (attempts 60-79)
    with open(path, "a") as fh:
        fh.write("0.001,0.0002,0.")                            # the torn row a kill leaves
    _run(path, n=130, seed=2, resume=True)
    assert path.read_text() == ref.read_text()


def test_stopping_at_n_and_going_on_is_the_longer_run(tmp_path):
    """The design does not depend on the budget: the first N attempts of a longer run are an N-run."""
    _run(tmp_path / "long.csv", n=150, seed=3)
    short = tmp_path / "short.csv"
    _run(short, n=67, seed=3)
    assert _rows(short) == _rows(tmp_path / "long.csv")[:68]
    _run(short, n=150, seed=3, resume=True)
    assert short.read_text() == (tmp_path / "long.csv").read_text()


def test_resume_with_other_design_parameters_is_refused(tmp_path):
    path = tmp_path / "s.csv"
    _run(path, n=50)
    with pytest.raises(InputError) as err:
        _run(path, n=80, active=ActiveDesign(warm_start=40, batch=25, explore=0.25, pool=10), resume=True)
    assert err.value.field == "design_batch"
    with pytest.raises(InputError) as err:
        _run(path, n=80, design="centred", resume=True)
    assert err.value.field == "design"


def _no_marker_sometimes(rng):
    u = rng.random()
    return "marker_not_seen" if u < 0.2 else ("success" if u < 0.6 else "pose_off")


def test_invalid_attempts_keep_their_slots(tmp_path):
    log = collect_samples(TASK1, 100, tmp_path / "s.csv", setup="scripted", design="active", active=SMALL,
                          setup_options={"script": _no_marker_sometimes}, progress=False)
    atts = log.attempts
    assert log.n_valid == 100 and len(atts) > 100 and any(not a.valid for a in atts)
    theta = np.array([a.theta for a in atts])
    same = np.all(theta == np.array([design_theta(TASK1.limits, 0, k, "centred") for k in range(len(atts))]),
                  axis=1)
    # blocks are counted in attempts, valid or not
    assert same[:SMALL.warm_start].all() and same[SMALL.warm_start:SMALL.warm_start + 20].sum() == 5


def test_kill_and_resume_via_the_command(tmp_path, monkeypatch):
    """A run killed at a random point and resumed in another process: the uninterrupted run's log."""
    monkeypatch.setenv("TASKPOSE_PROGRESS", "0")
    path = tmp_path / "s.csv"
    args = ["sample", "--task", "task2", "-o", str(path), "--setup", "scripted", "--workers", "1", "--seed", "7",
            "--design", "active", "--warm-start", "60", "--batch", "30"]
    env = dict(os.environ, TASKPOSE_PROGRESS="0")
    proc = subprocess.Popen([sys.executable, "-m", "taskpose", *args, "-n", "1000000"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        if path.exists() and len(path.read_bytes().splitlines()) > 150:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = read_log(path)
    assert len(done.attempts) > 100
    n = done.n_valid + 70
    assert main([*args, "-n", str(n), "--resume"]) == 0
    ref = tmp_path / "ref.csv"
    assert main([*args[:4], str(ref), *args[5:], "-n", str(n)]) == 0
    assert path.read_text() == ref.read_text()


# ------------------------------------------------------------------ what it is for
def _truth_error(task, path, n, truth):
    """Mean |p − p_true| of the BoundaryModel fitted on the first n attempts, on held-out centred draws
    and the axis grid of the controlled experiments."""
    atts = read_log(path).attempts[:n]
    theta, y = np.array([a.theta for a in atts]), np.array([a.y for a in atts])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        model = BoundaryModel(limits=task.limits).fit(theta, y)
    rng = np.random.default_rng(12345)
    q = [np.array([sample_displacement(task.limits, rng, "centred") for _ in range(3000)])]
    for k in range(6):
        axis = np.zeros((11, 6))
        axis[:, k] = np.linspace(*task.limits[k], 11)
        q.append(axis)
    q = np.vstack(q)
    return float(np.mean(np.abs(model.predict_proba(q) - truth(q))))


@pytest.mark.parametrize("task", [TASK1, TASK3], ids=["task1", "task3"])
def test_active_samples_fit_a_steep_truth_better_than_centred_ones(tmp_path, task):
    """A steep box at 0.6 of the limits (p(0) = 1, p < 0.05 at every single-axis limit): the boundary
    model's mean error against the truth, from 800 attempts of each design."""
    n, truth_spec = 800, ("product", [0.6] * 6, 0.05)
    truth = RegionSuccess.over(task, *truth_spec)
    errors = {}
    for name in ("centred", "active"):
        path = tmp_path / f"{name}.csv"
        _run(path, task=task, n=n, design=name, active=ActiveDesign(), truth=truth_spec, seed=21)
        errors[name] = _truth_error(task, path, n, truth)
    assert errors["active"] < 0.85 * errors["centred"], errors
