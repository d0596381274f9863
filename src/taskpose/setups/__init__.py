"""taskpose.setups: what a robot cell is, for the sampling procedure and the cells alike.

- ``protocol``: the ``Setup`` protocol a cell implements (real or simulated), its result
  types (``StageOutcome``, ``Check``) and ``SetupFault``
- ``marker``: ArUco markers (make, detect, pose), used by the cells that see one
- ``registry``: setups by name (``sim-ur5``, the default; ``sim``; ``scripted``), ``module:factory``
  or the entry-point group ``taskpose.setups`` (``make_setup``)

Both sides of the protocol import from here: ``taskpose.sampling`` (Algorithm 1,
which drives a cell) and the cells (``taskpose.sim``, ``taskpose.sampling.scripted``,
a real cell's plugin), so neither imports the other. ``marker`` (OpenCV) is not
imported by this package's ``__init__``.
"""
from .protocol import FAILURE_REASONS, Check, Setup, SetupFault, StageOutcome
from .registry import DEFAULT_SETUP, ENTRY_POINT_GROUP, available_setups, make_setup, register_setup, setup_factory

__all__ = ["Setup", "StageOutcome", "Check", "SetupFault", "FAILURE_REASONS", "ENTRY_POINT_GROUP", "DEFAULT_SETUP",
           "make_setup", "setup_factory", "available_setups", "register_setup"]
