"""One contract test over every registered setup: what Algorithm 1 relies on from a ``Setup``; and the registry."""
import math
import pickle

import numpy as np
import pytest

from taskpose import se3
from taskpose.errors import InputError
from taskpose.sampling import runner
from taskpose.sampling.procedure import attempt
from taskpose.sampling.runner import SetupCache, teach
from taskpose.sampling.scripted import ScriptedSetup
from taskpose.setups import Setup, available_setups, make_setup, registry, setup_factory
from taskpose.tasks import STAGES, builtin_task_names, load_task

#: The fast set checks every setup on this task (the cheapest of the MuJoCo cells); the slow set on the rest.
FAST_TASK = "task4"


def _cases():
    for kind in available_setups():
        for task_name in builtin_task_names():
            marks = [] if task_name == FAST_TASK else [pytest.mark.slow]
            yield pytest.param(kind, task_name, id=f"{kind}-{task_name}", marks=marks)


@pytest.mark.parametrize("kind, task_name", list(_cases()))
def test_setup_contract(kind, task_name):
    setup = make_setup(task_name, kind)
    assert isinstance(setup, Setup)
    assert setup.task.name == task_name
    assert isinstance(setup.name, str) and setup.name and isinstance(setup.version, str)
    assert se3.is_rigid(setup.hand_eye) and se3.is_rigid(setup.install_goal)
    T_marker_grasp = teach(setup, seed=0)
    assert se3.is_rigid(T_marker_grasp)
    # the same seed gives the same attempt (the log's reproducibility rests on it): two attempts
    first = attempt(setup, T_marker_grasp, 0, 3, theta=np.zeros(6))
    again = attempt(setup, T_marker_grasp, 0, 3, theta=np.zeros(6))
    assert (first.status, first.y, first.reason) == (again.status, again.y, again.reason)
    for stage in STAGES:
        a, b = first.forces[stage], again.forces[stage]
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9, abs=1e-9)
    assert first.status == "valid"
    assert all(math.isnan(f) or (np.isfinite(f) and f >= 0) for f in first.forces.values())


def test_the_builtins_are_registered_without_installing_anything():
    assert {"sim", "scripted"} <= set(available_setups())
    assert setup_factory("scripted") is ScriptedSetup
    import taskpose.sim

    assert setup_factory("sim") is taskpose.sim.make_setup


def test_a_registered_setup_and_a_module_factory_are_found(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTERED", {})
    made = []

    def factory(task, **options):
        made.append((task.name, options))
        return ScriptedSetup(task)

    registry.register_setup("bench-cell", factory)
    assert "bench-cell" in available_setups()
    assert isinstance(make_setup("task1", "bench-cell", marker_noise=(0.0, 0.0)), ScriptedSetup)
    assert made == [("task1", {"marker_noise": (0.0, 0.0)})]
    assert isinstance(make_setup("task1", "taskpose.sampling.scripted:ScriptedSetup"), ScriptedSetup)
    with pytest.raises(InputError, match="without ':'"):
        registry.register_setup("a:b", factory)


def test_a_plugin_of_the_entry_point_group_is_found(monkeypatch):
    class EntryPoint:
        name, value = "lab-cell", "taskpose.sampling.scripted:ScriptedSetup"

        def load(self):
            return ScriptedSetup

    monkeypatch.setattr(registry, "_entry_points", lambda: {"lab-cell": EntryPoint()})
    assert "lab-cell" in available_setups()
    assert isinstance(make_setup("task2", "lab-cell"), ScriptedSetup)


@pytest.mark.parametrize("kind, message", [
    ("no-such-cell", r"unknown setup 'no-such-cell'; expected one of \[.*'scripted'.*'sim'.*\] or module:factory"),
    ("taskpose.no_such_module:make", "cannot load setup factory 'taskpose.no_such_module:make'"),
    ("taskpose.sampling.scripted:NoSuchCell", "has no attribute 'NoSuchCell'"),
])
def test_an_unknown_setup_is_a_clear_error(kind, message):
    with pytest.raises(InputError, match=message) as info:
        make_setup("task1", kind)
    assert info.value.field == "setup"


def test_a_builtin_whose_factory_is_missing_is_an_error_not_another_cell(monkeypatch):
    import taskpose.sim

    monkeypatch.delattr(taskpose.sim, "make_setup")
    with pytest.raises(InputError, match="'sim'.*taskpose.sim.*no attribute 'make_setup'"):
        make_setup("task1", "sim")


def test_a_setup_cache_builds_once_per_key_and_travels_as_the_receivers_own(monkeypatch):
    built = []

    def counting(task, kind, **options):
        built.append((task.name, kind, options))
        return ScriptedSetup(task, **options)

    monkeypatch.setattr(runner, "make_setup", counting)
    task = load_task("task1")
    cache = SetupCache()
    a = cache.get(task, "scripted", ())
    assert cache.get(task, "scripted", ()) is a and len(cache) == 1
    cache.get(task, "scripted", (("marker_noise", (0.0, 0.0)),))
    assert len(built) == 2 and len(SetupCache()) == 0           # another run's cache is empty
    # pickled (to a worker), the cache arrives as that process's worker cache, without the parent's cells
    received = pickle.loads(pickle.dumps(cache))
    assert received is runner.worker_setups() and received is not cache


def test_a_cell_taught_once_teaches_every_run_alike():
    """``teach_seed`` (setups.protocol): without it each run's seed gives its own teaching (the
    marker's noise); with it every run gets that seed's teaching, whatever its own seed."""
    setup = make_setup("task1", "scripted", marker_noise=(0.0005, 0.002))
    assert getattr(setup, "teach_seed", None) is None
    assert not np.allclose(teach(setup, 1), teach(setup, 2), rtol=0, atol=1e-12)
    expected = teach(setup, 7)
    setup.teach_seed = 7
    for seed in (1, 2, 7):
        assert np.array_equal(teach(setup, seed), expected)


def test_the_ur5_cell_is_taught_once_the_slides_per_run():
    from taskpose.sim import make_setup as make_cell

    assert make_cell(load_task("task4"), arm="ur5", render=False).teach_seed == 0
    assert make_cell(load_task("task4"), arm="ur5", render=False, teach_seed=3).teach_seed == 3
    assert make_cell(load_task("task4"), render=False).teach_seed is None
