"""taskpose.sim: MuJoCo cells of the paper's four tasks, implementing ``taskpose.setups.Setup``.

``make_setup(task, **options)`` builds the cell of a built-in task (its part
names the cell (:mod:`taskpose.sim.cell`), composed of its physics with named accessors
(:mod:`~taskpose.sim.physics`), the arm's controller (:mod:`~taskpose.sim.controllers`), the
robot program (:mod:`~taskpose.sim.program`) and the task's logic (:mod:`~taskpose.sim.task_logic`);
:mod:`taskpose.sim.model` builds the MuJoCo model and holds its physics settings.
``make_setup(task, arm="ur5")`` builds the cell on the paper's UR5
(:mod:`taskpose.sim.ur5`) instead of the default slides and hinges;
``make_ur5_setup`` (the setup ``sim-ur5``) is that cell with the version-2 parts and the
geometry calibrated to Table 1 (:mod:`taskpose.sim.calibration`).
"""
__all__ = ["make_setup", "make_ur5_setup"]


def make_setup(task, **options):
    """The MuJoCo cell of ``task`` (a ``taskpose.tasks.Task``); ``options`` go to ``CellOptions``."""
    from .cell import MujocoCell

    return MujocoCell(task, **options)


def make_ur5_setup(task, **options):
    """The UR5 cell of ``task`` with the version-2 parts (``options`` go to ``CellOptions``)."""
    return make_setup(task, **{"arm": "ur5", "parts_version": 2, **options})
