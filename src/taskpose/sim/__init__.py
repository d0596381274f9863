"""taskpose.sim: MuJoCo cells of the paper's four tasks, implementing ``taskpose.setups.Setup``.

``make_setup(task, **options)`` builds the cell of a built-in task (its part
names the cell); see :mod:`taskpose.sim.cell` for the robot program and
:mod:`taskpose.sim.model` for the model and its physics settings.
``make_setup(task, arm="ur5")`` builds the cell on the paper's UR5
(:mod:`taskpose.sim.ur5`) instead of the default slides and hinges.
"""
__all__ = ["make_setup"]


def make_setup(task, **options):
    """The MuJoCo cell of ``task`` (a ``taskpose.tasks.Task``); ``options`` go to ``CellOptions``."""
    from .cell import MujocoCell

    return MujocoCell(task, **options)
