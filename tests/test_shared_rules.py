"""The rules written once: limits, θ in limit units, the model diameter, the scripted cell's p(θ), the attempt plan."""
import itertools
import math
import pickle
from types import SimpleNamespace

import numpy as np
import pytest

from taskpose.cloud import diameter
from taskpose.errors import InputError
from taskpose.sampling.plan import AttemptPlan, log_cell
from taskpose.success.synthetic import gaussian_success
from taskpose.tasks import check_limits, limit_units, load_task

TASK = load_task("task1")


# ------------------------------------------------------------------ limits
@pytest.mark.parametrize("row, sampling, box", [
    ([-0.01, 0.01], True, True),
    ([0.0, 0.01], True, True),         # 0 on the boundary is inside
    ([0.002, 0.01], False, True),      # misses the canonical grasp: a measured box only
    ([0.003, 0.003], False, True),     # flat: an axis that did not vary
    ([0.01, -0.01], False, False),
    ([-np.inf, 0.01], False, False),
])
def test_one_limit_rule_with_and_without_the_canonical_grasp(row, sampling, box):
    lim = np.array(TASK.limits)
    lim[0] = row
    for around, ok in ((True, sampling), (False, box)):
        if ok:
            assert np.array_equal(check_limits(lim, around_grasp=around), lim)
        else:
            with pytest.raises(InputError) as info:
                check_limits(lim, "t.json", around_grasp=around)
            assert info.value.field == "limits.tx" and "t.json" in str(info.value)


def test_rotation_limits_beyond_pi_are_degrees_but_rounding_is_not():
    lim = np.array(TASK.limits)
    lim[5] = [-math.pi, math.pi + 1e-13]           # Φ⁻¹'s |r| <= π, plus rounding
    check_limits(lim)
    lim[5] = [-5.0, 5.0]
    with pytest.raises(InputError, match="degrees") as info:
        check_limits(lim, around_grasp=False)
    assert info.value.field == "limits.rz"
    with pytest.raises(InputError, match=r"\(6, 2\)"):
        check_limits(np.zeros((6, 3)))


def test_limit_units_are_one_at_each_single_axis_limit_and_signed():
    lim = np.asarray(TASK.limits)
    for k, side in itertools.product(range(6), (0, 1)):
        theta = np.zeros(6)
        theta[k] = lim[k, side]
        u = limit_units(theta, lim)
        assert u[k] == (-1.0 if side == 0 else 1.0) and not np.delete(u, k).any()
    assert np.allclose(limit_units(lim[:, 1] / 2, lim), 0.5)


# ------------------------------------------------------------------ diameter
def test_diameter_is_the_brute_force_largest_distance():
    rng = np.random.default_rng(3)
    for n in (2, 3, 7, 60, 400):
        pts = rng.normal(size=(n, 3)) * [0.05, 0.02, 0.01]
        brute = max(np.linalg.norm(a - b) for a, b in itertools.combinations(pts, 2))
        assert diameter(pts) == pytest.approx(brute, rel=1e-12)
    flat = np.c_[rng.normal(size=(50, 2)), np.zeros(50)]     # no 3-D hull: every point compared
    brute = max(np.linalg.norm(a - b) for a, b in itertools.combinations(flat, 2))
    assert diameter(flat) == pytest.approx(brute, rel=1e-12)
    assert diameter(np.zeros((1, 3))) == 0.0


# ------------------------------------------------------------------ the scripted cell's p(θ)
def test_gaussian_success_is_its_formula_and_pickles():
    p = gaussian_success(TASK, width=0.4, peak=0.9)
    lim = np.asarray(TASK.limits)
    at_limit = np.zeros(6)
    at_limit[2] = lim[2, 0]
    assert p(at_limit) == pytest.approx(0.9 * math.exp(-1 / (2 * 0.4 ** 2)), rel=1e-12)
    assert p(np.zeros(6)) == 0.9 and p(lim[:, 1] * 1.01) == 0.0
    theta = np.random.default_rng(0).uniform(lim[:, 0], lim[:, 1], (5, 6))
    assert np.array_equal(pickle.loads(pickle.dumps(p))(theta), p(theta))
    assert p(theta.reshape(5, 1, 6)).shape == (5, 1)


# ------------------------------------------------------------------ the attempt plan
def test_the_plan_reruns_only_the_missing_valid_attempts_numbered_after_the_logged_ones():
    points = [SimpleNamespace(index=k, seed=10 + k, theta=(0.0,) * 6) for k in range(3)]
    plan = AttemptPlan(points, 2, 5, key=lambda p: p.index, describe=str)
    first = plan.round({}, 0)
    assert [(p.index, t) for p, t in first] == [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)]
    assert plan.first_round == 6
    outcomes = {0: [(1, True), (0, False)], 1: [(1, True), (1, True)], 2: [(0, False), (0, False)]}
    assert [(p.index, t) for p, t in plan.round(outcomes, 1)] == [(0, 2), (2, 2), (2, 3)]
    assert log_cell(True) == "1" and log_cell(np.float64(0.1)) == "0.1" and log_cell(math.nan) == "nan"
