"""The registry of robot cells: setups found by name, by ``module:factory`` or through plugins.

A setup factory is any callable ``factory(task, **options) -> Setup`` (``task`` a
``taskpose.tasks.Task``; a class whose ``__init__`` takes the task is one). The
registry works as the estimators' does (``taskpose.estimators.base``):

- built-in names, imported on first use: ``sim-ur5`` (:data:`DEFAULT_SETUP`: the MuJoCo cells
  of the four tasks on the UR5 with the version-2 parts, ``taskpose.sim.make_ur5_setup``, the
  cells the shipped task models come from), ``sim`` (the same cells on six slides and hinges
  with the version-1 parts, ``taskpose.sim.make_setup``, the cells of the data shipped before)
  and ``scripted`` (``ScriptedSetup``, a cell without physics);
- names registered in this process (``register_setup``: tests, notebooks);
- the entry-point group ``taskpose.setups`` of installed plugins (a real cell's
  package declares ``[project.entry-points."taskpose.setups"] ur5-lab =
  "mypkg.cell:make_cell"``);
- a ``package.module:factory`` spec, imported as given.

The built-ins are named here, not declared as entry points, so that they work
without reinstalling the package.
"""
from __future__ import annotations

from collections.abc import Callable

from ..errors import InputError
from ..plugins import entry_points, load_object
from ..tasks import Task, load_task

__all__ = ["ENTRY_POINT_GROUP", "DEFAULT_SETUP", "make_setup", "setup_factory", "available_setups",
           "register_setup"]

ENTRY_POINT_GROUP = "taskpose.setups"
#: The cell every command uses unless told otherwise: the one the shipped task models come from.
DEFAULT_SETUP = "sim-ur5"

# The built-in cells, imported on first use (MuJoCo and OpenCV load slowly).
_BUILTIN = {
    "sim": "taskpose.sim:make_setup",
    "sim-ur5": "taskpose.sim:make_ur5_setup",
    "scripted": "taskpose.sampling.scripted:ScriptedSetup",
}
_REGISTERED: dict[str, Callable] = {}


def register_setup(name: str, factory: Callable) -> None:
    """Make ``factory(task, **options) -> Setup`` available as ``name`` in this process."""
    if not isinstance(name, str) or not name or ":" in name:
        raise InputError(f"a setup name is a non-empty word without ':', got {name!r}", field="setup")
    if not callable(factory):
        raise InputError(f"the factory of setup {name!r} is not callable: {factory!r}", field="setup")
    _REGISTERED[name] = factory


def _entry_points() -> dict:
    return entry_points(ENTRY_POINT_GROUP)


def available_setups() -> list[str]:
    """Names accepted by ``make_setup``: built-ins, registered factories and plugins."""
    return sorted(set(_BUILTIN) | set(_REGISTERED) | set(_entry_points()))


def _load_spec(spec: str, what: str) -> Callable:
    return load_object(spec, field="setup", kind="setup factory", name=what)


def setup_factory(kind: str) -> Callable:
    """The factory behind a setup name or a ``module:factory`` spec; ``InputError`` when there is none."""
    kind = str(kind)
    if kind in _REGISTERED:
        return _REGISTERED[kind]
    if kind in _BUILTIN:
        return _load_spec(_BUILTIN[kind], kind)
    eps = _entry_points()
    if kind in eps:
        try:
            return eps[kind].load()
        except (ImportError, AttributeError) as exc:
            raise InputError(f"cannot load setup plugin {kind!r} ({eps[kind].value}): {exc}", field="setup") from None
    if ":" in kind:
        return _load_spec(kind, kind)
    raise InputError(f"unknown setup {kind!r}; expected one of {available_setups()} or module:factory",
                     field="setup")


def make_setup(task, kind: str = DEFAULT_SETUP, **options):
    """A cell for ``task`` (a ``Task``, a built-in task name or a task file): ``setup_factory(kind)(task, **options)``.

    Parameters
    ----------
    task : Task, name or path
    kind : a registered name (``available_setups()``: ``sim-ur5``, ``sim``, ``scripted``, plugins) or
        ``module:factory``
    **options : keyword arguments of the factory (``CellOptions`` for ``sim-ur5`` and ``sim``)

    Returns
    -------
    Setup
    """
    task = task if isinstance(task, Task) else load_task(task)
    return setup_factory(kind)(task, **options)
