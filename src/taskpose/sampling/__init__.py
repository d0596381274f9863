"""taskpose.sampling: the paper's sampling procedure (Sec. 3.2, Algorithm 1) over a ``Setup``.

The ``Setup`` protocol, the ArUco marker code and the registry of cells are in
``taskpose.setups`` (used by the cells as well); the protocol's names are
re-exported here.

- ``procedure``: one attempt of Algorithm 1 and the teaching of T_marker_grasp
- ``log``: the crash-safe, resumable sample log
- ``runner``: many attempts in parallel processes (``collect_samples``), each process's ``SetupCache``
- ``plan``: ``AttemptPlan``, rounds of seeded attempts over points, resumed from an append-only log
- ``validate``: the controlled per-axis experiments of Fig. 1
- ``scripted``: ``ScriptedSetup``, a cell without physics (tests, reference)
"""
from ..setups import Check, Setup, SetupFault, StageOutcome
from .procedure import Attempt, attempt, run_attempt, teach_marker_grasp
from .runner import collect_samples, make_setup

__all__ = ["Setup", "StageOutcome", "Check", "SetupFault", "Attempt", "attempt", "run_attempt",
           "teach_marker_grasp", "collect_samples", "make_setup"]
