"""One contract test over every kind of cell: what Algorithm 1 relies on from a ``Setup``."""
import math

import numpy as np
import pytest

from taskpose import se3
from taskpose.sampling.procedure import attempt
from taskpose.sampling.runner import make_setup, teach
from taskpose.sampling.setup import Setup
from taskpose.tasks import STAGES, builtin_task_names


def _sim_available():
    try:
        from taskpose import sim
    except ImportError:
        return False
    return hasattr(sim, "make_setup")


KINDS = [pytest.param("scripted", id="scripted"),
         pytest.param("sim", id="sim", marks=[pytest.mark.slow,
                                              pytest.mark.skipif(not _sim_available(), reason="no taskpose.sim")])]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("task_name", builtin_task_names())
def test_setup_contract(kind, task_name):
    setup = make_setup(task_name, kind)
    assert isinstance(setup, Setup)
    assert isinstance(setup.name, str) and setup.name and isinstance(setup.version, str)
    assert se3.is_rigid(setup.hand_eye) and se3.is_rigid(setup.install_goal)
    T_marker_grasp = teach(setup, seed=0)
    assert se3.is_rigid(T_marker_grasp)
    # the same seed gives the same attempt (the log's reproducibility rests on it)
    first = attempt(setup, T_marker_grasp, 0, 3, theta=np.zeros(6))
    again = attempt(setup, T_marker_grasp, 0, 3, theta=np.zeros(6))
    assert (first.status, first.y, first.reason) == (again.status, again.y, again.reason)
    for stage in STAGES:
        a, b = first.forces[stage], again.forces[stage]
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9, abs=1e-9)
    assert first.status == "valid"
    assert all(math.isnan(f) or (np.isfinite(f) and f >= 0) for f in first.forces.values())
